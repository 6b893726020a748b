"""The Python module `codetalker` (python/codetalker_module.cpp) against the original
implementation's outputs in ../shared/golden, with the promises of its docstrings:
streams in any piece sizes give the same frames, one model shared by threads gives the
frames of one caller with the GIL released, errors carry the library's messages.

Run by CTest (tests/CMakeLists.txt) with Debian's /usr/bin/python3, one entry per class:
    PYTHONPATH=build/python /usr/bin/python3 tests/python/test_module.py -v Golden
Missing ../shared material skips a test, or fails it when CODETALKER_REQUIRE_GOLDEN=1
(the rule of tests/support/test_support.h).
"""

import functools
import json
import os
import pathlib
import sys
import tempfile
import threading
import time
import unittest
import wave

import numpy as np

import codetalker

SOURCE = pathlib.Path(os.environ.get("CODETALKER_SOURCE_DIR", pathlib.Path(__file__).resolve().parents[2]))
# $CODETALKER_SHARED overrides the build-time path, as for the C++ tests.
SHARED = pathlib.Path(os.environ.get("CODETALKER_SHARED") or os.environ.get("CODETALKER_SHARED_DEFAULT")
                      or SOURCE.parent / "shared")

# tests/models/golden_cases.h: (golden folder, checkpoint folder, dataset, stage I, stage II)
GOLDEN_CASES = [
    ("golden-tiny-100/vocaset", "ckpt-tiny-100", "vocaset", "vocaset/vocaset_stage1.pth.tar",
     "vocaset/vocaset_stage2.pth.tar"),
    ("golden-tiny-100/BIWI", "ckpt-tiny-100", "BIWI", "BIWI/biwi_stage1.pth.tar", "BIWI/biwi_stage2.pth.tar"),
    ("golden-tiny-real/vocaset", "ckpt-tiny-real", "vocaset", "vocaset/vocaset_stage1.pth.tar",
     "vocaset/vocaset_stage2.pth.tar"),
]


def shared_required():
    return os.environ.get("CODETALKER_REQUIRE_GOLDEN", "") not in ("", "0")


def require_shared(rel):
    """shared/rel, or ends the test: a skip, a failure with CODETALKER_REQUIRE_GOLDEN=1."""
    path = SHARED / rel
    if path.exists():
        return path
    what = f"shared/ material absent: {rel} (shared/ at {SHARED})"
    if shared_required():
        raise AssertionError("CODETALKER_REQUIRE_GOLDEN=1 and " + what)
    raise unittest.SkipTest(what)


class Case:
    """A golden case's model options, inputs and the original's prediction."""

    def __init__(self, golden, ckpt, dataset, stage1, stage2):
        self.name = golden
        self.dir = require_shared("golden/" + golden)
        ck = require_shared("golden/" + ckpt)
        self.dataset = dataset
        self.options = dict(config=str(ck / "config" / dataset / "stage2.yaml"), checkpoint=ck / stage2,
                            vqvae=str(ck / stage1), wav2vec2=str(ck / "facebook/wav2vec2-base-960h"))
        with open(self.dir / "manifest.json") as f:
            self.manifest = json.load(f)
            self.condition = self.manifest["condition"]
        self.speech = np.load(self.dir / "input/audio_raw.npy")
        self.template = np.load(self.dir / "input/template.npy")
        self.gold = np.load(self.dir / "stage2_predict/vertices.npy")
        self.wav = self.dir / "input/speech.wav"

    def scale(self, gold):
        """max |gold - template| over the clip: the scale of the tolerances (as the C++ parity tests)."""
        return float(np.abs(gold - self.template.reshape(1, -1)).max())


@functools.lru_cache(maxsize=None)
def case(i):
    return Case(*GOLDEN_CASES[i])


@functools.lru_cache(maxsize=None)
def model(i, mode="exact"):
    return codetalker.Animator(**case(i).options, mode=mode)


def max_diff(a, b):
    return float(np.abs(a.astype(np.float64) - b).max())


class Golden(unittest.TestCase):
    def test_animate_matches_the_originals_prediction(self):
        for i in range(len(GOLDEN_CASES)):
            with self.subTest(case=GOLDEN_CASES[i][0]):
                c, m = case(i), model(i)
                self.assertEqual(m.vertex_dim, c.template.size)
                self.assertEqual(m.fps, 25.0 if c.dataset == "BIWI" else 30.0)
                self.assertEqual(m.dataset, c.dataset)
                self.assertEqual(m.mode, "exact")
                self.assertIn(c.condition, m.conditions)
                v = m.animate(c.speech, c.template, c.condition)
                self.assertIsInstance(v, np.ndarray)
                self.assertEqual(v.dtype, np.float32)
                self.assertEqual(v.shape, c.gold.shape)
                self.assertLessEqual(max_diff(v, c.gold), 1e-4 * c.scale(c.gold))
                # float64 speech, a (V, 3) template and a non-contiguous view are converted, not refused.
                self.assertTrue(np.array_equal(m.animate(c.speech.astype(np.float64), c.template.reshape(-1, 3),
                                                         c.condition), v))
                strided = np.repeat(c.speech, 2)[::2]
                self.assertFalse(strided.flags.c_contiguous)
                self.assertTrue(np.array_equal(m.animate(strided, c.template, c.condition), v))
                # The clip's file through load_audio gives the same samples, hence the same animation.
                speech = codetalker.load_audio(c.wav)
                self.assertEqual(speech.dtype, np.float32)
                self.assertTrue(np.array_equal(speech, c.speech))

    def test_style_interpolation_matches_the_originals(self):
        for i in range(len(GOLDEN_CASES)):
            with self.subTest(case=GOLDEN_CASES[i][0]):
                c, m = case(i), model(i)
                with open(c.dir / "stage2_style/style.json") as f:
                    style = json.load(f)
                gold = np.load(c.dir / "stage2_style/vertices.npy")
                v = m.animate(c.speech, c.template, style["condition"], condition2=style["condition2"],
                              style_weight=style["style_weight"])
                self.assertEqual(v.shape, gold.shape)
                self.assertLessEqual(max_diff(v, gold), 1e-4 * c.scale(gold))
                # Weight 1 is the first style alone; the interpolation differs from it.
                self.assertTrue(np.array_equal(
                    m.animate(c.speech, c.template, style["condition"], style["condition2"], 1.0),
                    m.animate(c.speech, c.template, style["condition"])))
                self.assertFalse(np.array_equal(v, m.animate(c.speech, c.template, style["condition"])))

    def test_progress_counts_the_frames(self):
        c, m = case(0), model(0)
        seen = []
        v = m.animate(c.speech, c.template, c.condition, progress=lambda done, total: seen.append((done, total)))
        frames = c.gold.shape[0]
        self.assertEqual(seen, [(k, frames) for k in range(1, frames + 1)])  # None returned: go on
        self.assertTrue(np.array_equal(v, m.animate(c.speech, c.template, c.condition)))


def stream_all(m, c, piece, dtype=np.float32, **kw):
    """Pushes the clip in `piece`-sample pieces; returns (frames, per-push frame counts, stream)."""
    s = m.stream(c.template, c.condition, **kw)
    out, counts = [], []
    speech = c.speech.astype(dtype)
    for i in range(0, speech.size, piece):
        f = s.push(speech[i:i + piece])
        assert f.dtype == np.float32 and f.ndim == 2 and f.shape[1] == m.vertex_dim, (f.dtype, f.shape)
        counts.append(f.shape[0])
        out.append(f)
    rest = s.finish()
    out.append(rest)
    counts.append(rest.shape[0])
    return np.concatenate(out), counts, s


class Streaming(unittest.TestCase):
    def test_pieces_of_any_size_give_the_offline_frame_count_and_the_same_frames(self):
        for i in (0, 1):  # VOCASET (0.1 s chunks) and BIWI (0.04 s)
            with self.subTest(case=GOLDEN_CASES[i][0]):
                c, m = case(i), model(i)
                ref, counts, s = stream_all(m, c, 320)
                self.assertEqual(ref.shape, c.gold.shape)  # the offline frame count
                self.assertEqual(s.frames_emitted, c.gold.shape[0])
                self.assertEqual(s.samples_received, c.speech.size)
                self.assertEqual(s.vertex_dim, m.vertex_dim)
                self.assertEqual(s.fps, m.fps)
                self.assertGreater(s.latency, 0)
                self.assertLessEqual(s.latency, 0.3)  # the dataset's default chunk and look-ahead
                odd, odd_counts, _ = stream_all(m, c, 17)
                self.assertIn(0, odd_counts)  # most 17-sample pieces determine no frame: (0, V*3) arrays
                self.assertTrue(np.array_equal(odd, ref))
                big, _, _ = stream_all(m, c, 4000, dtype=np.float64)
                self.assertTrue(np.array_equal(big, ref))
                # After finish: push is an error, finish returns no frames.
                with self.assertRaisesRegex(codetalker.Error, "push after finish"):
                    s.push(c.speech[:10])
                self.assertEqual(s.finish().shape, (0, m.vertex_dim))

    def test_unbounded_context_reproduces_the_originals_fed_back_frames(self):
        # Window mode with a window over the whole clip and context and look-ahead beyond it:
        # the frames the released loop feeds back at each step (stage2_predict/step_frames).
        for i in range(len(GOLDEN_CASES)):
            with self.subTest(case=GOLDEN_CASES[i][0]):
                c, m = case(i), model(i)
                steps = np.load(c.dir / "stage2_predict/step_frames.npy").reshape(c.gold.shape)
                s = m.stream(c.template, c.condition, mode="window", window=256, lookahead_s=1000, context_s=1000)
                early = s.push(c.speech)
                self.assertEqual(early.shape, (0, m.vertex_dim))  # the look-ahead is beyond the clip
                got = s.finish() - c.template.reshape(1, -1)
                self.assertEqual(got.shape, steps.shape)
                self.assertLessEqual(max_diff(got, steps), 1e-4 * float(np.abs(steps).max()))

    def test_streams_in_parallel_threads_and_after_their_animator_is_gone(self):
        c, m = case(0), model(0)
        ref, _, _ = stream_all(m, c, 320)
        results = {}
        threads = [threading.Thread(target=lambda p=p: results.__setitem__(p, stream_all(m, c, p)[0]))
                   for p in (17, 4000)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        self.assertTrue(np.array_equal(results[17], ref))
        self.assertTrue(np.array_equal(results[4000], ref))
        s = codetalker.Animator(**c.options).stream(c.template, c.condition)  # its Animator is dropped here
        late = np.concatenate([s.push(c.speech), s.finish()])
        self.assertTrue(np.array_equal(late, ref))

    def test_window_mode_and_settings(self):
        c, m = case(0), model(0)
        ref, _, _ = stream_all(m, c, 320)
        win, _, s = stream_all(m, c, 320, mode="window", window=8, lookahead_s=0.3)
        self.assertEqual(win.shape, ref.shape)
        self.assertFalse(np.array_equal(win, ref))  # the settings reach the stream
        self.assertLessEqual(s.latency, 0.1 + 0.3 + 0.005 + 1e-9)
        with self.assertRaisesRegex(codetalker.Error, "cannot stream"):
            m.stream(c.template, c.condition, mode="exact")


class Threads(unittest.TestCase):
    def test_two_threads_on_one_model_give_the_frames_of_one(self):
        c, m = case(0), model(0)
        other = m.conditions[0] if m.conditions[0] != c.condition else m.conditions[-1]
        styles = [(c.condition, None, 1.0), (other, c.condition, 0.25)]
        one = [m.animate(c.speech, c.template, *s) for s in styles]
        self.assertFalse(np.array_equal(one[0], one[1]))  # the styles differ, so the check has teeth
        two = [[], []]

        def work(k):
            for _ in range(2):
                two[k].append(m.animate(c.speech, c.template, *styles[k]))

        threads = [threading.Thread(target=work, args=(k,)) for k in (0, 1)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        for k in (0, 1):
            self.assertEqual(len(two[k]), 2)
            for v in two[k]:
                self.assertTrue(np.array_equal(v, one[k]), f"style {k}")

    def test_the_gil_is_released_while_frames_are_computed(self):
        # A pure-Python thread counts while animate runs. Were the GIL held through the
        # computation, the counter would stand still for the whole call; released, it never
        # waits much longer than the interpreter's switch interval (5 ms).
        c, m = case(2), model(2)
        speech = np.tile(c.speech, 3)
        stop = threading.Event()
        state = {"ticks": 0, "gap": 0.0}

        def count():
            last = time.perf_counter()
            while not stop.is_set():
                now = time.perf_counter()
                state["gap"] = max(state["gap"], now - last)
                state["ticks"] += 1
                last = now

        counter = threading.Thread(target=count)
        counter.start()
        try:
            while state["ticks"] == 0:
                time.sleep(0.001)
            state["gap"], before = 0.0, state["ticks"]
            t0 = time.perf_counter()
            m.animate(speech, c.template, c.condition)
            took = time.perf_counter() - t0
            gap, during = state["gap"], state["ticks"] - before
        finally:
            stop.set()
            counter.join()
        self.assertGreater(took, 0.1, "the clip is too short to tell")
        self.assertGreater(during, 0)
        self.assertLess(gap, took / 2, f"the counter stood still {gap:.3f} s of a {took:.3f} s animate")
        print(f"animate {took:.3f} s, longest counter pause {gap:.4f} s, {during} counts", file=sys.stderr)


def message(f):
    try:
        f()
    except codetalker.Error as e:
        return str(e)
    return "(no error)"


class Errors(unittest.TestCase):
    def test_errors_carry_the_librarys_messages(self):
        c, m = case(0), model(0)
        self.assertTrue(issubclass(codetalker.Error, RuntimeError))
        self.assertTrue(issubclass(codetalker.Cancelled, codetalker.Error))
        # Bad files: the message names the file.
        bad = dict(c.options, checkpoint=str(SHARED / "golden/ckpt-tiny-100/no-such.pth.tar"))
        self.assertIn("no-such.pth.tar", message(lambda: codetalker.Animator(**bad)))
        self.assertIn("no-such.wav", message(lambda: codetalker.load_audio("/nonexistent/no-such.wav")))
        self.assertIn("no-such.ply", message(lambda: codetalker.load_face("/nonexistent/no-such.ply")))
        # Unknown condition: the message lists the valid ones.
        unknown = message(lambda: m.animate(c.speech, c.template, "nobody"))
        self.assertIn("'nobody'", unknown)
        for name in m.conditions:
            self.assertIn(name, unknown)
        self.assertIn("'nobody'", message(lambda: m.animate(c.speech, c.template, c.condition, "nobody", 0.5)))
        self.assertIn("'nobody'", message(lambda: m.stream(c.template, "nobody")))
        self.assertIn("outside [0, 1]", message(lambda: m.animate(c.speech, c.template, c.condition, c.condition, 1.5)))
        # Short audio: one sample fewer than min_samples gives no frame; min_samples gives one.
        need = m.min_samples
        self.assertGreater(need, 1)
        self.assertIn("audio too short", message(lambda: m.animate(c.speech[:need - 1], c.template, c.condition)))
        self.assertEqual(m.animate(c.speech[:need], c.template, c.condition).shape, (1, m.vertex_dim))
        s = m.stream(c.template, c.condition)
        s.push(c.speech[:10])
        self.assertNotEqual(message(s.finish), "(no error)")
        # Wrong template size.
        self.assertIn("the model expects 100 vertices", message(lambda: m.animate(c.speech, c.template[:-3], c.condition)))
        self.assertIn("100 vertices", message(lambda: m.stream(c.template[:-3], c.condition)))
        # Unknown engine mode.
        self.assertIn("unknown engine mode 'fast'", message(lambda: codetalker.Animator(**c.options, mode="fast")))

    def test_bad_argument_shapes_and_types_raise_value_and_type_errors(self):
        c, m = case(0), model(0)
        with self.assertRaisesRegex(ValueError, "1-D"):
            m.animate(c.speech.reshape(2, -1), c.template, c.condition)
        with self.assertRaisesRegex(ValueError, r"\(V, 3\) or \(V\*3,\), got \(25, 12\)"):
            m.animate(c.speech, c.template.reshape(25, 12), c.condition)
        with self.assertRaisesRegex(ValueError, "got \\(301,\\)"):
            m.animate(c.speech, np.zeros(301, np.float32), c.condition)
        with self.assertRaises(TypeError):
            m.animate(c.speech, c.template, 7)
        with self.assertRaises(TypeError):
            m.animate(c.speech, c.template, c.condition, progress=3)
        with self.assertRaises(ValueError):
            codetalker.Animator(**c.options, threads=0)
        s = m.stream(c.template, c.condition)
        with self.assertRaisesRegex(ValueError, "1-D"):
            s.push(np.zeros((2, 2), np.float32))

    def test_progress_can_cancel_and_its_exceptions_come_through(self):
        c, m = case(0), model(0)
        calls = []

        def stop_at_third(done, total):
            calls.append(done)
            return done < 3

        with self.assertRaisesRegex(codetalker.Cancelled, "cancelled"):
            m.animate(c.speech, c.template, c.condition, progress=stop_at_third)
        self.assertEqual(calls, [1, 2, 3])  # stopped at the third frame

        def fail(done, total):
            if done == 2:
                raise KeyError("from the callback")
            return True

        with self.assertRaisesRegex(KeyError, "from the callback"):
            m.animate(c.speech, c.template, c.condition, progress=fail)
        # The model is unharmed.
        self.assertEqual(m.animate(c.speech, c.template, c.condition).shape, c.gold.shape)


class Files(unittest.TestCase):
    def test_load_face_reads_arrays_and_meshes(self):
        v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float32)
        with tempfile.TemporaryDirectory() as d:
            d = pathlib.Path(d)
            np.save(d / "t.npy", v)
            np.save(d / "flat.npy", v.reshape(-1).astype(np.float64))
            np.save(d / "bad.npy", np.zeros((2, 4), np.float32))
            (d / "t.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\n")
            verts, faces = codetalker.load_face(d / "t.npy")
            self.assertEqual(verts.dtype, np.float32)
            self.assertTrue(np.array_equal(verts, v))
            self.assertIsNone(faces)
            self.assertTrue(np.array_equal(codetalker.load_face(str(d / "flat.npy"))[0], v))
            self.assertIn("(V, 3)", message(lambda: codetalker.load_face(d / "bad.npy")))
            self.assertIn("subject", message(lambda: codetalker.load_face(d / "t.npy", "M1")))
            verts, faces = codetalker.load_face(d / "t.obj")
            self.assertTrue(np.array_equal(verts, v))
            self.assertEqual(faces.dtype, np.int32)
            self.assertTrue(np.array_equal(faces, [[0, 1, 2], [0, 2, 3]]))
        verts, faces = codetalker.load_face(SOURCE / "models/synth_face.ply")
        self.assertEqual(verts.shape, (4036, 3))
        self.assertEqual(faces.shape, (7888, 3))
        self.assertEqual(int(faces.min()), 0)
        self.assertEqual(int(faces.max()), 4035)

    def test_load_audio_reads_16_bit_wav_and_resamples(self):
        rng = np.random.default_rng(1)
        pcm = (rng.uniform(-0.5, 0.5, 8000) * 32767).astype("<i2")
        with tempfile.TemporaryDirectory() as d:
            for rate in (16000, 8000):
                path = pathlib.Path(d) / f"s{rate}.wav"
                with wave.open(str(path), "wb") as w:
                    w.setnchannels(1)
                    w.setsampwidth(2)
                    w.setframerate(rate)
                    w.writeframes(pcm.tobytes())
                s = codetalker.load_audio(path)
                self.assertEqual(s.dtype, np.float32)
                self.assertEqual(s.ndim, 1)
                if rate == 16000:
                    self.assertTrue(np.array_equal(s, pcm.astype(np.float32) / 32768))
                else:
                    self.assertEqual(s.size, 2 * pcm.size)  # resampled to 16 kHz
            (pathlib.Path(d) / "junk.wav").write_bytes(b"not audio at all")
            self.assertIn("junk.wav", message(lambda: codetalker.load_audio(pathlib.Path(d) / "junk.wav")))

    def test_every_function_class_and_property_has_a_docstring(self):
        self.assertRegex(codetalker.__version__, r"^\d+\.\d+\.\d+$")
        self.assertTrue(codetalker.__doc__)
        for name in ("Animator", "Stream", "Error", "Cancelled", "load_audio", "load_face"):
            self.assertTrue(getattr(codetalker, name).__doc__, name)
        for cls in (codetalker.Animator, codetalker.Stream):
            for name, attr in vars(cls).items():
                if not name.startswith("_"):
                    self.assertTrue(attr.__doc__, f"{cls.__name__}.{name}")
        self.assertIn("config", codetalker.Animator.__init__.__doc__)


class Bundled(unittest.TestCase):
    """The README's example with the bundled model (no ../shared needed)."""

    def test_the_readme_example_runs_on_the_bundled_model(self):
        m = codetalker.Animator(config=SOURCE / "config/synth/stage2.yaml",
                                checkpoint=SOURCE / "models/synth_stage2.pth.tar",
                                vqvae=SOURCE / "models/synth_stage1.pth.tar",
                                wav2vec2=SOURCE / "config/synth/wav2vec2")
        self.assertIn("SynthFace_01", m.conditions)
        self.assertEqual((m.fps, m.vertex_dim), (30.0, 4036 * 3))
        self.assertRegex(repr(m), r"<codetalker.Animator vocaset, 4036 vertices, 6 conditions, mode exact>")
        verts, _ = codetalker.load_face(SOURCE / "models/synth_face.ply")
        t = np.arange(16000) / 16000.0
        speech = (0.3 * np.sin(2 * np.pi * 180 * t) * (1 + np.sin(2 * np.pi * 3 * t))).astype(np.float32)
        v = m.animate(speech, verts, "SynthFace_01")
        self.assertEqual(v.shape[1], 4036 * 3)
        self.assertGreaterEqual(v.shape[0], 29)  # 1 s at 30 fps
        self.assertLessEqual(v.shape[0], 30)
        self.assertTrue(np.isfinite(v).all())
        self.assertGreater(float(np.abs(v - verts.reshape(1, -1)).max()), 0)  # the face moves
        s = m.stream(verts, "SynthFace_01")
        frames = np.concatenate([s.push(speech[:8000]), s.push(speech[8000:]), s.finish()])
        self.assertEqual(frames.shape, v.shape)


class TemplatePickle(unittest.TestCase):
    def test_load_face_reads_a_templates_pickle(self):
        pkl = require_shared("data/fixtures/templates_small_p4.pkl")
        verts, faces = codetalker.load_face(pkl, subject="M1")
        self.assertEqual(verts.shape, (50, 3))
        self.assertIsNone(faces)
        self.assertIn("no subject 'nobody'", message(lambda: codetalker.load_face(pkl, "nobody")))
        self.assertIn("needs a subject", message(lambda: codetalker.load_face(pkl)))


if __name__ == "__main__":
    unittest.main()
