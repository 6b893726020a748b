"""codetalker.Retarget and codetalker.Rig (python/characters_module.cpp) against the C++
classes: inputs and reference outputs come from write_character_fixtures (the C++ tests'
support: a small FIT, the facecap rig's known weight curves). Tolerances: the rig's solve
reproduces the frames within 0.5 % of their motion and recovers well-separated targets
within 0.05; the numbers equal the C++ ones exactly (streaming: within 1e-3).

Run by CTest (tests/CMakeLists.txt), one entry per class:
    CODETALKER_CHARACTER_FIXTURES=build/tests/write_character_fixtures PYTHONPATH=build/python \\
        /usr/bin/python3 tests/python/test_characters.py -v Rig
"""

import os
import pathlib
import subprocess
import tempfile
import threading
import unittest

import numpy as np

import codetalker
from test_module import SOURCE, require_shared

FACECAP = "data/ddcat-ai+open-ai-canvas/web/public/canvas/models/facecap.glb"
SEPARATED = ["jawOpen", "eyeBlink_L", "eyeBlink_R", "mouthSmile_L", "mouthSmile_R", "browInnerUp"]


def fixtures(*args):
    """A temporary folder with write_character_fixtures' files (args: the facecap rig or none)."""
    tool = os.environ.get("CODETALKER_CHARACTER_FIXTURES")
    if not tool:
        raise unittest.SkipTest("CODETALKER_CHARACTER_FIXTURES is not set (CTest sets it)")
    work = tempfile.TemporaryDirectory(prefix="ct-characters-")
    subprocess.run([tool, work.name, *map(str, args)], check=True)
    return work


class Retarget(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.work = fixtures()
        cls.dir = pathlib.Path(cls.work.name)
        cls.fit = cls.dir / "small.fit"
        cls.source = np.load(cls.dir / "source_clip.npy")
        cls.target = np.load(cls.dir / "target_clip.npy")
        cls.r = codetalker.Retarget(cls.fit)

    @classmethod
    def tearDownClass(cls):
        cls.work.cleanup()

    def test_apply_gives_the_cpp_retargets_frames(self):
        r = self.r
        self.assertEqual(r.source_vertices, 4036)
        self.assertEqual(self.source.shape[1], 3 * r.source_vertices)
        out = r.apply(self.source)
        self.assertEqual(out.dtype, np.float32)
        self.assertEqual(out.shape, (self.source.shape[0], 3 * r.target_vertices))
        np.testing.assert_array_equal(out, self.target)
        self.assertGreater(np.abs(out[1] - out[0]).max(), 0.01)  # the motion moved the target
        np.testing.assert_array_equal(r.apply(self.source.reshape(len(self.source), -1, 3)), self.target)
        np.testing.assert_array_equal(r.apply(self.source.astype(np.float64)), self.target)
        self.assertEqual(r.target_template.shape, (r.target_vertices, 3))
        self.assertEqual(r.target_faces.dtype, np.int32)
        self.assertEqual(r.target_faces.shape[1], 3)
        self.assertLess(r.target_faces.max(), r.target_vertices)

    def test_streamed_frames_equal_the_clip(self):
        for t, frame in enumerate(self.source):
            np.testing.assert_array_equal(self.r.apply_frame(frame), self.target[t])
        np.testing.assert_array_equal(self.r.apply_frame(self.source[3].reshape(-1, 3)), self.target[3])

    def test_the_cli_writes_the_same_frames(self):
        cli = pathlib.Path(codetalker.__file__).parents[2] / "codetalker"  # build/codetalker beside build/python
        if not cli.exists():
            self.skipTest(f"no CLI at {cli}")
        out = self.dir / "cli.npy"
        subprocess.run([str(cli), "-q", "retarget", "apply", "--fit", str(self.fit), "--vertices",
                        str(self.dir / "source_clip.npy"), "--out", str(out)], check=True)
        np.testing.assert_array_equal(self.r.apply(self.source), np.load(out))

    def test_threads_share_one_retarget(self):
        results = [None] * 4

        def work(i):
            results[i] = self.r.apply(self.source)

        threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        for out in results:
            np.testing.assert_array_equal(out, self.target)

    def test_bad_input_names_the_file(self):
        fit = str(self.fit)
        for bad in (self.source[:, :-3], self.source[0]):
            with self.assertRaises(codetalker.BadValueError) as e:
                self.r.apply(bad)
            self.assertIsInstance(e.exception, ValueError)
        self.assertIn(fit, str(self._raises(lambda: self.r.apply(self.source[:, :-3]))))
        nan = self.source.copy()
        nan[1, 5] = np.nan
        self.assertIn("frame 1 has a NaN", str(self._raises(lambda: self.r.apply(nan))))
        self.assertIn(fit, str(self._raises(lambda: self.r.apply_frame(nan[1]))))
        self.assertIn(fit, str(self._raises(lambda: self.r.apply_frame(self.source[0, :-3]))))
        missing = self.dir / "missing.fit"
        with self.assertRaises(FileNotFoundError) as e:
            codetalker.Retarget(missing)
        self.assertIsInstance(e.exception, codetalker.MissingFileError)
        self.assertIn(str(missing), str(e.exception))
        (self.dir / "bad.fit").write_text('{"format": "something else"}')
        with self.assertRaises(codetalker.FormatError) as e:
            codetalker.Retarget(self.dir / "bad.fit")
        self.assertIn(str(self.dir / "bad.fit"), str(e.exception))

    def _raises(self, call):
        with self.assertRaises(codetalker.BadValueError) as e:
            call()
        return e.exception


class Rig(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.path = require_shared(FACECAP)
        cls.work = fixtures(cls.path)
        d = pathlib.Path(cls.work.name)
        cls.truth = np.load(d / "facecap_truth.npy")
        cls.frames = np.load(d / "facecap_frames.npy")
        cls.solved = np.load(d / "facecap_solved.npy")
        cls.rig = codetalker.Rig(cls.path)

    @classmethod
    def tearDownClass(cls):
        cls.work.cleanup()

    def test_names_and_arkit_names(self):
        rig = self.rig
        self.assertEqual(rig.num_targets, 52)
        self.assertEqual(rig.vertex_dim, 2694 * 3)
        self.assertEqual(len(rig.names), 52)
        arkit = dict(zip(rig.names, rig.arkit_names))
        self.assertEqual(arkit["jawOpen"], "jawOpen")
        self.assertEqual(arkit["eyeBlink_L"], "eyeBlinkLeft")
        self.assertEqual(arkit["mouthSmile_R"], "mouthSmileRight")
        self.assertNotIn(None, rig.arkit_names)  # facecap's 52 are ARKit's 52
        self.assertEqual(codetalker.Rig(self.path, mesh="head").names, rig.names)
        self.assertEqual(codetalker.Rig(self.path, mesh=2).names, rig.names)

    def test_known_weight_curves_are_recovered(self):
        rig = self.rig
        weights, names = rig.solve(self.frames)
        self.assertEqual(names, rig.names)
        self.assertEqual(weights.dtype, np.float32)
        self.assertEqual(weights.shape, self.truth.shape)
        np.testing.assert_array_equal(weights, self.solved)  # the C++ solve's numbers
        self.assertTrue(((weights >= 0) & (weights <= 1)).all())
        base = rig.pose(np.zeros(rig.num_targets, np.float32))
        residual = np.linalg.norm(rig.pose(weights) - self.frames) / np.linalg.norm(self.frames - base)
        self.assertLess(100 * residual, 0.5)
        for name in SEPARATED:
            k = names.index(name)
            self.assertLess(np.abs(weights[:, k] - self.truth[:, k]).max(), 0.05, name)
        np.testing.assert_array_equal(rig.solve(self.frames.reshape(len(self.frames), -1, 3))[0], weights)

    def test_streaming_gives_the_whole_clips_weights(self):
        rig = codetalker.Rig(self.path)
        for _ in range(2):  # reset() starts over
            streamed = np.stack([rig.solve_next(f) for f in self.frames])
            self.assertEqual(streamed.shape, self.solved.shape)
            # float rounding of the batch's matrix products against per-frame ones: ~1e-4
            self.assertLess(np.abs(streamed - self.solved).max(), 1e-3)
            rig.reset()
        self.rig.solve(self.frames[:5])  # a whole-clip solve leaves the stream alone
        np.testing.assert_array_equal(rig.solve_next(self.frames[0]), streamed[0])

    def test_bad_input_names_the_file(self):
        rig, path = codetalker.Rig(self.path), str(self.path)
        for bad, part in ((self.frames[:2, :-3], "2694 vertices"), (self.frames[0], "(T, V*3) or (T, V, 3)")):
            with self.assertRaises(codetalker.BadValueError) as e:
                rig.solve(bad)
            self.assertIn(part, str(e.exception))
        with self.assertRaises(codetalker.BadValueError) as e:
            rig.solve(self.frames[:2, :-3])
        self.assertIn(path, str(e.exception))
        nan = self.frames[:3].copy()
        nan[2, 7] = np.nan
        with self.assertRaises(codetalker.BadValueError) as e:
            rig.solve(nan)
        self.assertIn(path, str(e.exception))
        self.assertIn("frame 2 has a NaN", str(e.exception))
        # Streaming: a bad frame is refused and leaves the stream where it was.
        for bad in (nan[2], self.frames[0, :-3]):
            with self.assertRaises(codetalker.BadValueError) as e:
                rig.solve_next(bad)
            self.assertIn(path, str(e.exception))
        np.testing.assert_array_equal(rig.solve_next(self.frames[0]), codetalker.Rig(self.path).solve_next(self.frames[0]))
        with self.assertRaises(codetalker.BadValueError):
            codetalker.Rig(self.path, smooth=-1)
        with tempfile.TemporaryDirectory() as d:
            missing = pathlib.Path(d) / "missing.glb"
            with self.assertRaises(FileNotFoundError) as e:
                codetalker.Rig(missing)
            self.assertIn(str(missing), str(e.exception))
            corrupt = pathlib.Path(d) / "corrupt.glb"
            corrupt.write_bytes(b"glTF this is no binary glTF")
            with self.assertRaises(codetalker.FormatError) as e:
                codetalker.Rig(corrupt)
            self.assertIn(str(corrupt), str(e.exception))
        face = SOURCE / "models/synth_face.ply"
        with self.assertRaises(codetalker.FormatError) as e:
            codetalker.Rig(face)
        self.assertIn("no morph targets", str(e.exception))
        with self.assertRaises(codetalker.FormatError):
            codetalker.Rig(self.path, mesh="no such mesh")


if __name__ == "__main__":
    unittest.main()
