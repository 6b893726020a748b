"""The Python module `codetalker` (python/codetalker_module.cpp) against the original
implementation's outputs in ../shared/golden, with the promises of its docstrings:
streams in any piece sizes give the same frames, one model shared by threads gives the
frames of one caller with the GIL released, errors carry the library's messages.

Run by CTest (tests/CMakeLists.txt) with Debian's /usr/bin/python3, one entry per class:
    PYTHONPATH=build/python /usr/bin/python3 tests/python/test_module.py -v Golden
Missing ../shared material skips a test, or fails it when CODETALKER_REQUIRE_GOLDEN=1
(the rule of tests/support/test_support.h).
"""

import _thread
import errno
import functools
import json
import operator
import os
import pathlib
import subprocess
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
        for cls, builtin in ((codetalker.FileError, OSError), (codetalker.MissingFileError, FileNotFoundError),
                             (codetalker.FormatError, ValueError), (codetalker.BadValueError, ValueError)):
            self.assertTrue(issubclass(cls, codetalker.Error) and issubclass(cls, builtin), cls)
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

    def test_errors_are_the_builtin_exceptions_python_code_catches(self):
        c, m = case(0), model(0)
        missing = "/nonexistent/no-such.pth.tar"
        with self.assertRaises(FileNotFoundError) as e:
            codetalker.Animator(**dict(c.options, checkpoint=missing))
        self.assertIsInstance(e.exception, codetalker.MissingFileError)
        self.assertEqual((e.exception.errno, e.exception.filename), (errno.ENOENT, missing))
        self.assertTrue(str(e.exception).startswith(missing + ": "), str(e.exception))  # the message, not OSError's
        with self.assertRaises(FileNotFoundError):
            codetalker.load_audio("/nonexistent/no-such.wav")
        with self.assertRaises(FileNotFoundError):
            codetalker.Animator(**dict(c.options, wav2vec2="/nonexistent/wav2vec2"))
        with self.assertRaisesRegex(FileNotFoundError, "stage-I checkpoint not found") as e:  # a file the config names
            codetalker.Animator(**dict(c.options, vqvae=None), overrides=["vqvae_pretrained_path", "/nonexistent/s1.tar"])
        self.assertEqual(e.exception.filename, "/nonexistent/s1.tar")
        with tempfile.TemporaryDirectory() as d:
            folder = pathlib.Path(d) / "a-folder.npy"  # exists, cannot be read as a file
            folder.mkdir()
            with self.assertRaises(OSError) as e:
                codetalker.load_face(folder)
            self.assertIsInstance(e.exception, codetalker.FileError)
            self.assertNotIsInstance(e.exception, FileNotFoundError)
            self.assertEqual(e.exception.errno, errno.EISDIR)
            self.assertIn("a-folder.npy", str(e.exception))
            if os.geteuid() != 0:  # root reads any file
                locked = pathlib.Path(d) / "locked.npy"
                np.save(locked, c.template)
                locked.chmod(0)
                with self.assertRaises(OSError) as e:
                    codetalker.load_face(locked)
                self.assertEqual(e.exception.errno, errno.EACCES)
            junk = pathlib.Path(d) / "junk.wav"
            junk.write_bytes(b"not audio at all")
            with self.assertRaises(ValueError) as e:
                codetalker.load_audio(junk)
            self.assertIsInstance(e.exception, codetalker.FormatError)
        for bad in (lambda: m.animate(c.speech, c.template, "nobody"),
                    lambda: m.animate(c.speech, c.template, c.condition, c.condition, 1.5),
                    lambda: m.animate(c.speech[:10], c.template, c.condition),
                    lambda: m.animate(c.speech, c.template[:-3], c.condition),
                    lambda: m.animate(c.speech.reshape(2, -1), c.template, c.condition),
                    lambda: codetalker.Animator(**c.options, mode="fast")):
            with self.assertRaises(ValueError) as e:
                bad()
            self.assertIsInstance(e.exception, codetalker.BadValueError)

    def test_messages_are_the_clis(self):
        cli = pathlib.Path(codetalker.__file__).parents[2] / "codetalker"  # build/codetalker beside build/python
        if not cli.exists():
            self.skipTest(f"no CLI at {cli}")
        c = case(0)
        o = dict(c.options, checkpoint="/nonexistent/no-such.pth.tar")
        run = subprocess.run([str(cli), "-q", "predict", "--config", o["config"], "--checkpoint", o["checkpoint"],
                              "--vqvae", o["vqvae"], "--wav2vec2", o["wav2vec2"], "--wav", str(c.wav),
                              "--template", str(c.dir / "input/template.npy"), "--condition", c.condition,
                              "--out", os.devnull], capture_output=True, text=True)
        self.assertEqual(run.returncode, 1)
        self.assertEqual(run.stderr.strip(), "codetalker: error: " + message(lambda: codetalker.Animator(**o)))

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


class Interrupt(unittest.TestCase):
    def test_ctrl_c_stops_animate_between_frames(self):
        # interrupt_main() marks SIGINT pending as Ctrl-C would. The calls below are all C
        # (map, operator.call, partial), so Python's own check between bytecodes cannot run
        # until list() returns: only animate's check between frames raises it before `after`.
        c, m = case(2), model(2)
        after = []
        calls = [_thread.interrupt_main, functools.partial(m.animate, c.speech, c.template, c.condition),
                 functools.partial(after.append, "animate returned")]
        with self.assertRaises(KeyboardInterrupt):
            list(map(operator.call, calls))
        self.assertEqual(after, [])
        # The model is unharmed; without a pending interrupt animate runs to its end.
        self.assertEqual(m.animate(c.speech, c.template, c.condition).shape, c.gold.shape)


def glb_json(data):
    """The JSON chunk of a .glb (magic, version 2, then the chunk)."""
    import struct
    magic, version, length = struct.unpack_from("<4sII", data)
    assert (magic, version, length) == (b"glTF", 2, len(data)), (magic, version, length)
    size, kind = struct.unpack_from("<II", data, 12)
    assert kind == 0x4E4F534A  # "JSON"
    return json.loads(data[20:20 + size])


class Export(unittest.TestCase):
    def test_glb_of_an_animation_is_the_clis_export(self):
        m = codetalker.Animator.bundled()
        verts, faces = codetalker.load_face(codetalker.bundled_files().face)
        t = np.arange(8000) / 16000.0
        speech = (0.3 * np.sin(2 * np.pi * 180 * t) * (1 + np.sin(2 * np.pi * 3 * t))).astype(np.float32)
        v = m.animate(speech, verts, "SynthFace_02")
        data = codetalker.glb_bytes(v, verts, faces, m.fps)
        doc = glb_json(data)
        self.assertEqual((doc["extras"]["frames"], doc["extras"]["fps"], doc["extras"]["morph"]), (v.shape[0], 30, "pca"))
        one_per_frame = glb_json(codetalker.glb_bytes(v, verts, faces, m.fps, basis=0, interpolation="step"))
        self.assertEqual(one_per_frame["extras"]["morph"], "frames")
        self.assertEqual(len(one_per_frame["meshes"][0]["primitives"][0]["targets"]), v.shape[0])
        with tempfile.TemporaryDirectory() as d:
            d = pathlib.Path(d)
            wav = d / "speech.wav"
            with wave.open(str(wav), "wb") as w:
                w.setnchannels(1)
                w.setsampwidth(2)
                w.setframerate(16000)
                w.writeframes((speech * 32767).astype("<i2").tobytes())
            stats = codetalker.export_glb(d / "anim.glb", v, verts, faces, m.fps, audio=wav)
            self.assertEqual((stats["frames"], stats["vertices"], stats["triangles"]), (v.shape[0], 4036, 7888))
            self.assertLessEqual(stats["max_error"], 1e-4 * stats["face_size"])
            self.assertEqual(stats["bytes"], (d / "anim.glb").stat().st_size)
            self.assertEqual((d / "anim.wav").read_bytes(), wav.read_bytes())
            self.assertEqual(glb_json((d / "anim.glb").read_bytes())["extras"]["audio"], "anim.wav")
            # The same file as `codetalker export` of the same frames.
            cli = pathlib.Path(codetalker.__file__).parents[2] / "codetalker"
            if cli.exists():
                np.save(d / "anim.npy", v)
                subprocess.run([str(cli), "-q", "export", "--vertices", str(d / "anim.npy"), "--mesh",
                                str(codetalker.bundled_files().face), "--out", str(d / "cli.glb")], check=True)
                self.assertEqual((d / "cli.glb").read_bytes(), data)
        with self.assertRaises(codetalker.BadValueError):
            codetalker.glb_bytes(v, verts, faces, m.fps, interpolation="cubic")
        with self.assertRaisesRegex(ValueError, "frames"):
            codetalker.glb_bytes(v[:, :-3], verts, faces, m.fps)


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


    def test_bundled_finds_its_files_from_any_folder(self):
        files = codetalker.bundled_files()
        self.assertTrue(files.checkpoint.is_file() and files.face.is_file() and files.config.is_file())
        self.assertTrue((files.configs / "vocaset/stage2.yaml").is_file())
        here = os.getcwd()
        with tempfile.TemporaryDirectory() as d:
            os.chdir(d)
            try:
                m = codetalker.Animator.bundled(mode="cached")
            finally:
                os.chdir(here)
        self.assertEqual((m.mode, m.vertex_dim), ("cached", 4036 * 3))
        self.assertIn("SynthFace_01", m.conditions)
        exact = m.with_mode("exact")
        self.assertEqual((exact.mode, m.mode), ("exact", "cached"))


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
