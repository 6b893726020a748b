"""Speech-driven 3D facial animation (CodeTalker, CVPR 2023).

numpy in and out; the GIL is released while models load and frames are computed:

    m = codetalker.Animator.bundled()                  # the demo model installed with the package
    vertices, faces = codetalker.load_face(codetalker.bundled_files().face)
    speech = codetalker.load_audio("clip.wav")        # float32, 16 kHz mono
    v = m.animate(speech, vertices, m.conditions[0])   # float32 (T, V*3) at m.fps
    codetalker.export_glb("clip.glb", v, vertices, faces, m.fps, audio="clip.wav")
    s = m.stream(vertices, m.conditions[0])
    frames = s.push(chunk)                             # float32 (k, V*3), k >= 0
    rest = s.finish()

Your own model: Animator(config=..., checkpoint=..., vqvae=..., wav2vec2=...).

Your own head and a blendshape rig (docs/RETARGET.md, docs/RIG.md):

    r = codetalker.Retarget("head.fit")                # made by `codetalker retarget fit`
    head = r.apply(v)                                  # float32 (T, Vt*3) on the target's vertices
    rig = codetalker.Rig("character.glb")              # its mesh with morph targets
    weights, names = rig.solve(head)                   # float32 (T, K) in [0, 1]; rig.arkit_names
    w = rig.solve_next(r.apply_frame(frame))           # streaming: (K,) per frame; rig.reset()

Errors are codetalker.Error (a RuntimeError) with the library's message, the text the CLI
prints; each is also the built-in exception Python code expects: MissingFileError is a
FileNotFoundError, FileError an OSError (a file that cannot be read), FormatError (a
malformed file) and BadValueError (a bad argument: shape, condition, weight, mode, audio too
short) are ValueErrors. A cancelled animate raises Cancelled; Ctrl-C (KeyboardInterrupt)
stops animate between frames.
"""

import pathlib
from typing import Optional

from ._codetalker import (Animator, BadValueError, Cancelled, Error, FileError, FormatError, MissingFileError, Retarget,
                          Rig, Stream, __version__, export_glb, glb_bytes, load_audio, load_face)
from ._types import BundledFiles, GlbStats

__all__ = ["Animator", "Stream", "Retarget", "Rig", "Error", "FileError", "MissingFileError", "FormatError", "BadValueError", "Cancelled",
           "load_audio", "load_face", "export_glb", "glb_bytes", "bundled_files", "BundledFiles", "GlbStats",
           "__version__"]

for _t in (Animator, Stream, Retarget, Rig, BundledFiles, GlbStats):
    _t.__module__ = __name__


def _data_roots():
    here = pathlib.Path(__file__).absolute().parent
    yield here / "data"  # a wheel (pip install): package data
    # cmake --install: PREFIX/lib/python3/dist-packages/codetalker, the model in PREFIX/share/codetalker
    if len(here.parents) > 3:
        yield here.parents[3] / "share/codetalker"


def bundled_files() -> BundledFiles:
    """Where the bundled model, configs and face are: the package's data (a wheel), the
    installed tree's share/codetalker (cmake --install) or the build tree's link to
    the checkout. codetalker.MissingFileError when none has them."""
    tried = []
    for root in _data_roots():
        if (root / "models/synth_stage2.pth.tar").is_file():
            synth = root / "config/synth"
            return BundledFiles(config=synth / "stage2.yaml", checkpoint=root / "models/synth_stage2.pth.tar",
                                vqvae=root / "models/synth_stage1.pth.tar", wav2vec2=synth / "wav2vec2",
                                face=root / "models/synth_face.ply", configs=root / "config")
        tried.append(str(root))
    raise MissingFileError("bundled model not found (models/synth_stage2.pth.tar) in " + ", ".join(tried) +
                           ": install codetalker with pip or its .deb")


def _bundled(cls, mode: str = "exact", threads: Optional[int] = None) -> Animator:
    f = bundled_files()
    return cls(config=f.config, checkpoint=f.checkpoint, vqvae=f.vqvae, wav2vec2=f.wav2vec2, mode=mode,
               threads=threads)


_bundled.__doc__ = """Loads the bundled demonstration model (bundled_files(); trained on synthetic
speech and a generated face, models/README.md), from any folder. mode and threads as for
Animator(). Its face: codetalker.load_face(codetalker.bundled_files().face)."""
Animator.bundled = classmethod(_bundled)
del Optional
