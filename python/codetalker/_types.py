"""The package's plain data types, shared by __init__.py and the stubs (__init__.pyi)."""

import pathlib
from typing import NamedTuple, TypedDict


class BundledFiles(NamedTuple):
    """The bundled demonstration model's files (models/README.md): trained on synthetic data."""

    config: pathlib.Path  # stage-II config (config/synth/stage2.yaml)
    checkpoint: pathlib.Path  # stage-II checkpoint
    vqvae: pathlib.Path  # stage-I checkpoint
    wav2vec2: pathlib.Path  # the speech encoder's architecture folder
    face: pathlib.Path  # the neutral face it animates (.ply with triangles)
    configs: pathlib.Path  # the folder of every config (config/: vocaset, BIWI, synth)


class GlbStats(TypedDict):
    """What export_glb returns: the file's frames, vertices, triangles, morph targets (one per
    frame or PCA), the face size (bounding-box diagonal), the largest vertex error of the
    morph reconstruction (model units) and the file's size."""

    frames: int
    vertices: int
    triangles: int
    targets: int
    one_per_frame: bool
    face_size: float
    max_error: float
    bytes: int
