"""Baselines that condition on the demonstration without an inner loop (outside the paper).

TecNets (James et al. 2018): an embedding network maps a demo (its first and last frames) to a
unit vector, the task embedding; a control network reads the query image with the embedding
tiled over it. Trained with the control loss plus TecNets' hinge loss: each task's support
embedding must be closer (cosine) to the embedding of another demo of the same task than to
any other task's, by a margin.

Contextual: the demo's last frame and its last-minus-first difference concatenated with the
query image as input channels of one conv net.

Both decode the place with a grid head (M x M logits, cross-entropy, P = T(argmax) as the CL
head does): our choice, so that the baselines use the stronger decoder of the benchmark.
"""

from __future__ import annotations

import dataclasses

import torch
from torch import nn

from learned.methods.layers import ConvNormRelu, add_coordinates
from learned.methods.base import MetaModel, MethodConfig
from perception.errors import UserError


TECNETS_ONLY = ("embedding", "margin", "hinge_weight")


@dataclasses.dataclass
class ContextConfig(MethodConfig):
    method: str = "tecnets"  # or "contextual"
    embedding: int = 20
    margin: float = 0.1
    hinge_weight: float = 1.0

    def __post_init__(self):
        super().__post_init__()
        if self.method not in ("tecnets", "contextual"):
            raise UserError(f"unknown context method '{self.method}'")
        if self.method == "contextual":  # no embedding and no hinge loss: TecNets' fields do nothing
            unused = [f.name for f in dataclasses.fields(ContextConfig)
                      if f.name in TECNETS_ONLY and getattr(self, f.name) != f.default]
            if unused:
                raise UserError(f"contextual has no task embedding or hinge loss: {', '.join(unused)} "
                                f"{'is a TecNets option' if len(unused) == 1 else 'are TecNets options'}")


def grid_decoder(in_channels: int, channels: int) -> nn.Sequential:
    """R/4 features -> one logit per cell (pooled to M x M by the caller)."""
    return nn.Sequential(ConvNormRelu(in_channels, channels, 3), ConvNormRelu(channels, channels, 3),
                         nn.Conv2d(channels, 1, 1))


def to_grid(logits: torch.Tensor, grid_size: int) -> torch.Tensor:
    return nn.functional.adaptive_avg_pool2d(logits, grid_size)[:, 0]


def stem(in_channels: int, channels: int) -> nn.Sequential:
    return nn.Sequential(ConvNormRelu(in_channels + 2, channels, 3, 2), ConvNormRelu(channels, channels, 3, 2))


class TecNets(MetaModel):
    output_heads = ("C",)

    def __init__(self, config: ContextConfig):
        super().__init__()
        self.config = config
        c = config.channels
        self.embedder = nn.Sequential(stem(6, c), ConvNormRelu(c, c, 3, 2))
        self.embedding = nn.Linear(c, config.embedding)
        self.control_stem = stem(3, c)
        self.control = grid_decoder(c + config.embedding, c)

    def embed(self, demos: torch.Tensor) -> torch.Tensor:
        """B x T x 3 x R x R (or T x 3 x R x R) -> unit task embeddings, B x E (or E)."""
        single = demos.dim() == 4
        demos = demos[None] if single else demos
        pair = torch.cat([demos[:, 0], demos[:, -1]], dim=1)
        pooled = self.embedder(add_coordinates(pair)).mean(dim=(2, 3))
        embedding = nn.functional.normalize(self.embedding(pooled), dim=1)
        return embedding[0] if single else embedding

    def predict(self, query: torch.Tensor, demo: torch.Tensor) -> dict[str, torch.Tensor]:
        features = self.control_stem(add_coordinates(query))
        embedding = self.embed(demo)[None, :, None, None].expand(features.shape[0], -1, *features.shape[2:])
        logits = self.control(torch.cat([features, embedding], dim=1))
        return {"grid_logits": to_grid(logits, self.config.grid_size)}

    def batch_loss(self, support: torch.Tensor, query_demo: torch.Tensor | None) -> torch.Tensor:
        """TecNets' hinge loss over the batch: s_i . q_i must beat s_j . q_i (j != i) by the margin."""
        if query_demo is None or support.shape[0] < 2:
            return support.new_zeros(())
        s, q = self.embed(support), self.embed(query_demo)
        similarity = q @ s.T  # [i, j] = q_i . s_j
        positive = similarity.diagonal()[:, None]
        hinge = torch.relu(self.config.margin - positive + similarity)
        off_diagonal = ~torch.eye(len(s), dtype=torch.bool, device=s.device)
        return self.config.hinge_weight * hinge[off_diagonal].mean()


class Contextual(MetaModel):
    output_heads = ("C",)

    def __init__(self, config: ContextConfig):
        super().__init__()
        self.config = config
        self.stem = stem(9, config.channels)
        self.decoder = grid_decoder(config.channels, config.channels)

    def predict(self, query: torch.Tensor, demo: torch.Tensor) -> dict[str, torch.Tensor]:
        context = torch.cat([demo[-1], demo[-1] - demo[0]])[None].expand(query.shape[0], -1, -1, -1)
        logits = self.decoder(self.stem(add_coordinates(torch.cat([query, context], dim=1))))
        return {"grid_logits": to_grid(logits, self.config.grid_size)}
