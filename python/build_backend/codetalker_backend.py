"""The PEP 517 build backend of codetalker's Python package (pyproject.toml): no
dependencies beyond Python's standard library, nothing downloaded.

`pip install --no-build-isolation .` or `pip wheel --no-build-isolation .` calls build_wheel,
which drives the project's CMake: it builds the target codetalker_python in an existing build
folder when there is one ($CODETALKER_BUILD_DIR, `--config-settings build-dir=DIR`, or the
checkout's build/ of scripts/setup.sh: up to date, nothing is compiled twice), or configures
build/ as scripts/setup.sh does, then zips the package (python/codetalker/), the compiled
module and the bundled model, configs and face (models/, config/) as package data.
"""

import base64
import hashlib
import importlib.machinery
import os
import pathlib
import re
import shutil
import subprocess
import sys
import sysconfig
import zipfile

SOURCE = pathlib.Path(__file__).resolve().parents[2]
NAME = "codetalker"
# Package data (paths in the checkout): what codetalker.bundled_files() names.
DATA_FILES = ["models/synth_stage1.pth.tar", "models/synth_stage2.pth.tar", "models/synth_face.ply",
              "models/README.md"]
DATA_DIRS = ["config"]
PACKAGE_FILES = ["__init__.py", "__init__.pyi", "_types.py", "py.typed"]


def _version():
    text = (SOURCE / "CMakeLists.txt").read_text()
    m = re.search(r"project\(\s*codetalker\s+VERSION\s+([0-9.]+)", text)
    if not m:
        raise RuntimeError(f"{SOURCE / 'CMakeLists.txt'}: no project(codetalker VERSION x.y.z)")
    return m.group(1)


def _tag():
    interpreter = f"cp{sys.version_info.major}{sys.version_info.minor}"
    platform = re.sub(r"[-.]", "_", sysconfig.get_platform())
    return f"{interpreter}-{interpreter}{sys.abiflags}-{platform}"


def _dist_info():
    return f"{NAME}-{_version()}.dist-info"


def _metadata():
    readme = (SOURCE / "README.md").read_text().split("\n## ", 1)[0]
    return (f"Metadata-Version: 2.1\nName: {NAME}\nVersion: {_version()}\n"
            "Summary: Speech-driven 3D facial animation (CodeTalker, CVPR 2023): the Python API of the C++ library\n"
            f"Requires-Python: =={sys.version_info.major}.{sys.version_info.minor}.*\n"
            "Requires-Dist: numpy\nDescription-Content-Type: text/markdown\n\n" + readme)


def _wheel_file():
    return f"Wheel-Version: 1.0\nGenerator: codetalker_backend\nRoot-Is-Purelib: false\nTag: {_tag()}\n"


def _build_dir(config_settings):
    chosen = os.environ.get("CODETALKER_BUILD_DIR") or (config_settings or {}).get("build-dir")
    return pathlib.Path(chosen).absolute() if chosen else SOURCE / "build"


def _log(message):
    print("codetalker_backend: " + message, file=sys.stderr, flush=True)


def _run(cmd):
    _log(" ".join(str(c) for c in cmd))
    subprocess.run([str(c) for c in cmd], check=True, cwd=SOURCE)


def _build_module(config_settings):
    """Builds codetalker_python; returns the compiled module's path."""
    build = _build_dir(config_settings)
    cmake = shutil.which("cmake") or "cmake"
    if not (build / "CMakeCache.txt").is_file():  # configure as scripts/setup.sh does
        cmd = [cmake, "-S", SOURCE, "-B", build, "-DCMAKE_BUILD_TYPE=Release"]
        if shutil.which("ninja"):
            cmd += ["-G", "Ninja"]
        if shutil.which("ccache"):
            cmd += ["-DCMAKE_CXX_COMPILER_LAUNCHER=ccache"]
        _run(cmd)
    _run([cmake, "--build", build, "--target", "codetalker_python"])
    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    module = build / "python" / NAME / ("_codetalker" + suffix)
    if not module.is_file():
        found = sorted(p.name for p in (build / "python" / NAME).glob("_codetalker*.so"))
        raise RuntimeError(f"{module}: not built (found {found or 'none'}); the build folder {build} makes the module "
                           f"for its PYTHON_EXECUTABLE, not for {sys.executable}")
    return module


def _package_files(module):
    """(path in the wheel, file on disk) of everything the package holds."""
    pkg = SOURCE / "python" / NAME
    files = [(f"{NAME}/{f}", pkg / f) for f in PACKAGE_FILES]
    files.append((f"{NAME}/{module.name}", module))
    files += [(f"{NAME}/data/{f}", SOURCE / f) for f in DATA_FILES]
    for d in DATA_DIRS:
        for p in sorted((SOURCE / d).rglob("*")):
            if p.is_file():
                files.append((f"{NAME}/data/{p.relative_to(SOURCE).as_posix()}", p))
    return files


def _record_line(name, data):
    digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
    return f"{name},sha256={digest},{len(data)}"


def get_requires_for_build_wheel(config_settings=None):
    return []


def prepare_metadata_for_build_wheel(metadata_directory, config_settings=None):
    info = pathlib.Path(metadata_directory) / _dist_info()
    info.mkdir(parents=True, exist_ok=True)
    (info / "METADATA").write_text(_metadata())
    (info / "WHEEL").write_text(_wheel_file())
    return info.name


def build_wheel(wheel_directory, config_settings=None, metadata_directory=None):
    module = _build_module(config_settings)
    name = f"{NAME}-{_version()}-{_tag()}.whl"
    out = pathlib.Path(wheel_directory) / name
    tmp = out.with_name(out.name + ".part")
    info = _dist_info()
    record = []
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as z:
        def add(arcname, data, mode=0o644):
            entry = zipfile.ZipInfo(arcname, date_time=(2020, 1, 1, 0, 0, 0))
            entry.external_attr = (0o100000 | mode) << 16
            entry.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(entry, data)
            record.append(_record_line(arcname, data))

        for arcname, path in _package_files(module):
            add(arcname, path.read_bytes(), 0o755 if arcname.endswith(".so") else 0o644)
        add(f"{info}/METADATA", _metadata().encode())
        add(f"{info}/WHEEL", _wheel_file().encode())
        add(f"{info}/top_level.txt", f"{NAME}\n".encode())
        record.append(f"{info}/RECORD,,")
        z.writestr(zipfile.ZipInfo(f"{info}/RECORD", date_time=(2020, 1, 1, 0, 0, 0)), "\n".join(record) + "\n")
    tmp.replace(out)
    _log(f"wrote {out}")
    return name
