"""Training of the demo colour corrector (learned.methods.colour_constancy) on every demo of a
training split (human and robot, and each mirrored). Each step corrupts a batch of clean demos
as the paper's enhancement does (Sec. IV-A, Test Set 2's levels): a random RGB cast, or a
corruption that is no cast (pixel noise, test2's new table colour) or nothing. The loss is the
corrected demo's squared error against the clean demo for a cast, and against the demo itself
otherwise: what is no cast must be left as it is."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import torch

from learned.config import check_mapping, merged, option
from learned.data.task_data import TaskData, enhance_demo, to_images
from learned.methods.colour_constancy import ColourCorrectorConfig, DemoColourCorrector, correct_demo, save_corrector, uncast
from learned.methods.layers import hue_saturation_value
from learned.training.checkpoint import CheckpointError, load_config, load_training_state, load_weights
from learned.training.train import check_finite, pick_device, summary_writer
from perception.background_repaint import background_colour
from perception.errors import UserError


@dataclasses.dataclass
class CorrectorTrainConfig:
    """How the colour corrector is trained (`train-colour-corrector`); config.json keeps it
    under "training" for --resume."""

    data: Path | None = option(None, "a training split from make-demos (all its demos are used)")
    iterations: int = option(3000, "training steps (a cosine decay of the step size over them)")
    batch: int = option(32, "demos per step")
    lr: float = option(1e-3, "Adam's initial step size")
    seed: int = option(0, "seed of the initialisation, the batches and the corruptions")
    save_every: int = option(500, "checkpoint (weights and training state) every N steps")
    validation: Path | None = option(None, "a split whose human demos measure the corrector at the end")

    def __post_init__(self):
        for name in ("iterations", "batch", "save_every"):
            if getattr(self, name) < 1:
                raise UserError(f"{name} must be at least 1, got {getattr(self, name)}")
        if not self.lr > 0:
            raise UserError(f"lr must be positive, got {self.lr}")


# What a training demo goes through: a cast, or what is no cast (nothing, pixel noise, a
# table repainted in any colour: a saturated table alone must not pass for a cast).
CORRUPTIONS = {"rgb_transform": 0.4, "none": 0.2, "background_colour": 0.16, "gaussian_noise": 0.08,
               "uniform_noise": 0.08, "salt_and_pepper": 0.08}


def corrupt(clean: torch.Tensor, kind: str, rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """A clean demo (T x 3 x R x R) -> (the demo corrupted by `kind`, what correcting it should
    give): the clean demo for a cast, the corrupted demo itself for every other kind, which a
    colour correction must leave alone (a repainted table is the scene's, not the camera's)."""
    if kind == "none":
        return clean, clean
    observed = repainted(clean, rng) if kind == "background_colour" else enhance_demo(clean, kind, rng)
    return observed, clean if kind == "rgb_transform" else observed


def corrupted_batch(clean: torch.Tensor, rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """corrupt() on each of a batch of clean demos (B x T x 3 x R x R), kinds drawn from CORRUPTIONS."""
    kinds, weights = zip(*CORRUPTIONS.items())
    pairs = [corrupt(demo, kind, rng) for demo, kind in zip(clean, rng.choice(kinds, size=len(clean), p=weights))]
    return torch.stack([o for o, _ in pairs]), torch.stack([t for _, t in pairs])


def repainted(frames: torch.Tensor, rng: np.random.Generator) -> torch.Tensor:
    """Test Set 2's new table colour on a demo (T x 3 x R x R in [0, 1])."""
    pixels = (frames.movedim(-3, -1) * 255).round().to(torch.uint8).cpu().numpy()
    return to_images(background_colour(pixels, rng), frames.device)


def corrector_loss(corrector: DemoColourCorrector, observed, target) -> torch.Tensor:
    """The corrected demo's squared error, each pixel weighted by 1 + 4 x its target saturation:
    the bins' colours are what the demo is read for, and they are a small part of it."""
    gain, offset = corrector(observed)
    corrected = torch.stack([uncast(o, g, b) for o, g, b in zip(observed, gain, offset)])
    _, saturation, _ = hue_saturation_value(target)
    return ((corrected - target).pow(2).sum(-3) * (1 + 4 * saturation)).mean() / 3


def human_demos(path: Path) -> np.ndarray:
    data = TaskData.load(path)
    if "human" not in data.demos:
        raise UserError(f"{path} holds no human demos")
    return data.demos["human"][data.has_demo["human"]]


def training_demos(path: Path) -> np.ndarray:
    """Every demo of the split, human and robot, and each mirrored left to right: more scenes
    to learn the cast from than the human demos alone (the corrector overfits those)."""
    data = TaskData.load(path)
    demos = np.concatenate([data.demos[d][data.has_demo[d]] for d in data.demos])
    return np.concatenate([demos, demos[:, :, :, ::-1]])


def validate(corrector: DemoColourCorrector, demos: np.ndarray, seed: int, device) -> dict:
    """Per corruption: the mean absolute colour error (0-255) of the demo against what
    correcting it should give, before and after correction, and how often the corrector
    changed the demo at all."""
    rng = np.random.default_rng(seed)
    report = {}
    corrector.eval()
    for kind in CORRUPTIONS:
        before, after, changed = [], [], []
        for frames in demos:
            observed, target = corrupt(to_images(frames, device), kind, rng)
            corrected = correct_demo(corrector, observed)
            before.append(float((observed - target).abs().mean()) * 255)
            after.append(float((corrected - target).abs().mean()) * 255)
            changed.append(corrected is not observed)
        report[kind] = {"error_before": round(float(np.mean(before)), 2), "error_after": round(float(np.mean(after)), 2),
                        "corrected_fraction": round(float(np.mean(changed)), 3)}
    corrector.train()
    return report


def resumed_config(out: Path) -> CorrectorTrainConfig:
    """The training config of the corrector run in `out`; fields it lacks take their defaults."""
    config = load_config(out)
    if config.get("kind") != "colour-corrector" or "training" not in config:
        raise CheckpointError(f"{out}: not a colour corrector run to resume")
    return merged(CorrectorTrainConfig(), check_mapping(CorrectorTrainConfig, config["training"], "training"))


def train_corrector(config: CorrectorTrainConfig, out: Path, resume: bool = False, device: str = "auto") -> dict:
    """Trains the corrector into `out` (checkpoints every config.save_every steps, TensorBoard
    in out/tensorboard; with `resume`, continues exactly where the run in `out` stopped) and
    returns its report: the training config and, with config.validation, the errors per
    corruption."""
    from tqdm import tqdm

    out = Path(out)
    if config.data is None:
        raise UserError("a training split is needed (--data)")
    if not resume and (out / "config.json").exists():
        raise UserError(f"{out} holds a corrector already; use --resume or another --out")
    settings = {key: str(value) if isinstance(value, Path) else value
                for key, value in dataclasses.asdict(config).items()}
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    device = pick_device(device)
    demos = training_demos(Path(config.data))
    corrector = DemoColourCorrector(ColourCorrectorConfig()).to(device)
    optimizer = torch.optim.Adam(corrector.parameters(), lr=config.lr)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, config.iterations)
    start = 0
    if resume:
        load_weights(out, corrector)
        start = load_training_state(out, optimizer, rng)
        # The optimizer's restored rate is the schedule's at `start`; the cosine goes on from there.
        schedule.last_epoch = start
    writer = summary_writer(out, start if resume else None)
    progress = tqdm(range(start, config.iterations), desc="colour corrector", mininterval=5,
                    initial=start, total=config.iterations)
    for step in progress:
        clean = to_images(demos[rng.choice(len(demos), config.batch)], device)
        observed, target = corrupted_batch(clean, rng)
        loss = corrector_loss(corrector, observed, target)
        check_finite(step + 1, out, loss=loss)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        schedule.step()
        progress.set_postfix(loss=f"{loss.item() * 255 ** 2:.1f}")
        writer.add_scalar("loss", loss.item(), step + 1)
        if (step + 1) % config.save_every == 0 and step + 1 < config.iterations:
            check_finite(step + 1, out, model=corrector)
            save_corrector(out, corrector, {"training": settings}, optimizer, step + 1, rng)
    writer.close()
    report = {"training": settings}
    if config.validation:
        report["validation"] = {"data": str(config.validation),
                                **validate(corrector, human_demos(Path(config.validation)), config.seed, device)}
        print(json.dumps(report["validation"], indent=1))
    check_finite(config.iterations, out, model=corrector)
    save_corrector(out, corrector, report, optimizer, config.iterations, rng)
    return report
