"""A small program over the installed package, for `mypy --strict` (tests/packaging/test_wheel.sh):
the stubs (codetalker/__init__.pyi, py.typed) must type every call here."""

import pathlib
import sys

import numpy as np
import numpy.typing as npt

import codetalker


def animate(wav: pathlib.Path, out: pathlib.Path) -> int:
    model = codetalker.Animator.bundled(mode="cached")
    vertices, faces = codetalker.load_face(codetalker.bundled_files().face)
    speech: npt.NDArray[np.float32] = codetalker.load_audio(wav)
    try:
        frames = model.animate(speech, vertices, model.conditions[0], condition2=model.conditions[1],
                               style_weight=0.5, progress=lambda done, total: done < total + 1)
    except (FileNotFoundError, codetalker.BadValueError) as e:
        print(e, file=sys.stderr)
        return 1
    stream = model.stream(vertices, model.conditions[0], chunk_s=0.1)
    pieces = [stream.push(speech[i:i + 1600]) for i in range(0, speech.size, 1600)] + [stream.finish()]
    streamed = np.concatenate(pieces)
    if faces is not None:
        stats: codetalker.GlbStats = codetalker.export_glb(out, frames, vertices, faces, model.fps, audio=wav)
        print(stats["targets"], len(codetalker.glb_bytes(frames, vertices, faces, model.fps, basis=0)))
    print(frames.shape, streamed.shape, stream.latency, model.with_mode("exact").mode, codetalker.__version__)
    return 0


def characters(fit: pathlib.Path, rig_file: pathlib.Path, frames: npt.NDArray[np.float32]) -> list[str]:
    """Typed only (not run: it needs a FIT and a rig): Retarget and Rig as their docs use them."""
    retarget = codetalker.Retarget(fit)
    head: npt.NDArray[np.float32] = retarget.apply(frames)
    rig = codetalker.Rig(rig_file, mesh="head", smooth=0.02, max_iterations=50)
    weights, names = rig.solve(head)
    streamed = [rig.solve_next(retarget.apply_frame(f)) for f in frames]
    rig.reset()
    arkit = [a for a in rig.arkit_names if a is not None]
    print(weights.shape, len(streamed), retarget.target_faces.shape, rig.pose(weights[0]).shape)
    return names + arkit


if __name__ == "__main__":
    sys.exit(animate(pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])))
