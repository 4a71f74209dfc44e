"""A Drake-readable UR5 description built offline from the PyPI package `example-robot-data`.

The package (BSD, by the Gepetto team at LAAS-CNRS) ships the ROS `ur_description` URDF with
STL collision meshes, which Drake refuses, and COLLADA visuals, which Drake's renderers do not
draw. On first use we convert both to OBJ into a per-version cache directory and write a URDF
that points at them. Visual meshes are decimated because the camera renders them every time a
goal predictor asks for an image.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import os
import re
import shutil
import tempfile
from pathlib import Path

import numpy as np

UR5_LINK_MESHES = ("base", "shoulder", "upperarm", "forearm", "wrist1", "wrist2", "wrist3")
UR5_JOINT_NAMES = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
# Triangles kept per visual sub-mesh: enough to look like a UR5, cheap to render.
_VISUAL_FACE_BUDGET = 1500
_CACHE_FORMAT_VERSION = "2"


def example_robot_data_share_dir() -> Path:
    """The installed `share/example-robot-data` directory, or a clear error."""
    try:
        distribution = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as error:
        raise RuntimeError(
            "the PyPI package 'example-robot-data' is not installed; run `make install`"
        ) from error
    share_dir = Path(distribution.locate_file("cmeel.prefix/share/example-robot-data"))
    if not (share_dir / "robots/ur_description/urdf/ur5_robot.urdf").is_file():
        raise RuntimeError(f"example-robot-data is installed but has no UR5 URDF under {share_dir}")
    return share_dir


def default_cache_root() -> Path:
    root = os.environ.get("PICK_TO_BIN_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "pick_to_bin"
    )
    return Path(root)


def ur5_urdf_path(cache_root: Path | None = None) -> Path:
    """Path of the converted UR5 URDF, converting the package's meshes on first use."""
    share_dir = example_robot_data_share_dir()
    version = importlib.metadata.version("example-robot-data")
    key = hashlib.sha1(f"{version}-{_CACHE_FORMAT_VERSION}-{share_dir}".encode()).hexdigest()[:10]
    target_dir = (cache_root or default_cache_root()) / f"ur5-{version}-{key}"
    urdf_path = target_dir / "ur5.urdf"
    if urdf_path.is_file():
        return urdf_path
    target_dir.parent.mkdir(parents=True, exist_ok=True)
    # Build in a scratch directory and rename: a crash or a concurrent worker never leaves
    # a half-written cache behind.
    scratch_dir = Path(tempfile.mkdtemp(prefix="ur5-", dir=target_dir.parent))
    try:
        _convert_description(share_dir / "robots/ur_description", scratch_dir)
        try:
            scratch_dir.rename(target_dir)
        except OSError:
            if not urdf_path.is_file():
                raise
    finally:
        shutil.rmtree(scratch_dir, ignore_errors=True)
    return urdf_path


def _convert_description(description_dir: Path, out_dir: Path) -> None:
    import trimesh  # only the first use converts: a process that finds the cache skips the import

    mesh_dir = description_dir / "meshes/ur5"
    visual_elements = {}
    for link_mesh in UR5_LINK_MESHES:
        collision = trimesh.load(mesh_dir / f"collision/{link_mesh}.stl", force="mesh")
        collision.export(out_dir / f"{link_mesh}_collision.obj", include_normals=True)
        visual_elements[link_mesh] = _convert_visual(
            mesh_dir / f"visual/{link_mesh}.dae", out_dir, link_mesh
        )
    urdf_text = (description_dir / "urdf/ur5_robot.urdf").read_text()
    urdf_text = _rewrite_meshes(urdf_text, visual_elements)
    (out_dir / "ur5.urdf").write_text(urdf_text)


def _convert_visual(dae_path: Path, out_dir: Path, link_mesh: str) -> str:
    """Writes one OBJ per material colour and returns the URDF <visual> elements for them."""
    import trimesh

    scene = trimesh.load(dae_path, force="scene")
    meshes_by_colour: dict[tuple, list] = {}
    for node_name in scene.graph.nodes_geometry:
        transform, geometry_name = scene.graph[node_name]
        mesh = scene.geometry[geometry_name].copy()
        mesh.apply_transform(transform)
        colour = tuple(int(c) for c in mesh.visual.material.main_color[:3])
        meshes_by_colour.setdefault(colour, []).append(mesh)
    elements = []
    for index, (colour, meshes) in enumerate(sorted(meshes_by_colour.items())):
        merged = trimesh.util.concatenate(
            [trimesh.Trimesh(m.vertices, m.faces, process=True) for m in meshes]
        )
        if len(merged.faces) > _VISUAL_FACE_BUDGET:
            merged = merged.simplify_quadric_decimation(face_count=_VISUAL_FACE_BUDGET)
        file_name = f"{link_mesh}_visual_{index}.obj"
        merged.export(out_dir / file_name, include_normals=True)
        rgba = " ".join(f"{c / 255.0:.3f}" for c in colour) + " 1"
        elements.append(
            f'<visual><geometry><mesh filename="{file_name}"/></geometry>'
            f'<material name="{link_mesh}_{index}"><color rgba="{rgba}"/></material></visual>'
        )
    return "\n    ".join(elements)


def _rewrite_meshes(urdf_text: str, visual_elements: dict[str, str]) -> str:
    # Gazebo blocks mean nothing to Drake; transmissions stay, they become the actuators.
    urdf_text = re.sub(r"<gazebo.*?</gazebo>", "", urdf_text, flags=re.S)
    urdf_text = re.sub(r"\s*<hardwareInterface>[^<]*</hardwareInterface>", "", urdf_text)
    for link_mesh, elements in visual_elements.items():
        urdf_text = re.sub(
            rf"<visual>\s*<geometry>\s*<mesh filename=\"[^\"]*/visual/{link_mesh}\.dae\"/>"
            r"\s*</geometry>\s*</visual>",
            elements,
            urdf_text,
        )
        urdf_text = urdf_text.replace(
            f"package://example-robot-data/robots/ur_description/meshes/ur5/collision/{link_mesh}.stl",
            f"{link_mesh}_collision.obj",
        )
    if ".dae" in urdf_text or ".stl" in urdf_text:
        raise RuntimeError("UR5 URDF conversion left a mesh Drake cannot read")
    return urdf_text


def ur5_joint_limits(urdf_path: Path) -> dict[str, tuple[float, float, float]]:
    """(lower, upper, velocity) per joint, read from the URDF's <limit> tags."""
    limits = {}
    for name, lower, upper, velocity in re.findall(
        r'<joint name="(\w+)" type="revolute">.*?<limit effort="[^"]+" '
        r'lower="([^"]+)" upper="([^"]+)" velocity="([^"]+)"/>',
        Path(urdf_path).read_text(),
        flags=re.S,
    ):
        limits[name] = (float(lower), float(upper), float(velocity))
    return limits


def ur5_standard_dh_transform(q: np.ndarray) -> np.ndarray:
    """X_BaseTool0 from the UR5's published standard Denavit-Hartenberg table.

    Universal Robots' table: d1 = 0.089159, a2 = -0.425, a3 = -0.39225, d4 = 0.10915,
    d5 = 0.09465, d6 = 0.0823, alpha = (pi/2, 0, 0, pi/2, -pi/2, 0). The minus signs on a2 and
    a3 are UR's convention; the link lengths are 0.425 and 0.39225 m.
    """
    d = (0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823)
    a = (0.0, -0.425, -0.39225, 0.0, 0.0, 0.0)
    alpha = (np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0)
    transform = np.eye(4)
    for theta, d_i, a_i, alpha_i in zip(q, d, a, alpha):
        ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha_i), np.sin(alpha_i)
        transform = transform @ np.array(
            [
                [ct, -st * ca, st * sa, a_i * ct],
                [st, ct * ca, -ct * sa, a_i * st],
                [0.0, sa, ca, d_i],
                [0.0, 0.0, 0.0, 1.0],
            ]
        )
    return transform
