"""Build the FMUs from our C sources.

For each device: write a source FMU (modelDescription.xml, and in sources/
the generated variable header, the buildDescription, the shared glue and the
device's model.c), compile it with cmake through fmpy's build support, and
zip it into build/fmus/<Model>.fmu. Nothing here is committed; the folder
is git-ignored.
"""

from __future__ import annotations

import os
import shutil
import zipfile
from pathlib import Path

from fmus.variables import FmuDefinition

C_DIR = Path(__file__).parent / "c"
SHARED_SOURCES = ("fmi_glue.c", "fmi_glue.h", "planar_chain.h")
REPO_ROOT = Path(__file__).resolve().parent.parent


def fmu_dir() -> Path:
    """Where built FMUs live: $EXOTWIN_FMU_DIR, or build/fmus in the checkout."""
    return Path(os.environ.get("EXOTWIN_FMU_DIR", REPO_ROOT / "build" / "fmus"))


class FmuNotBuilt(FileNotFoundError):
    """An FMU the command needs is not in the build folder (the user's set-up, not a bug)."""


def fmu_path(model_name: str) -> Path:
    path = fmu_dir() / f"{model_name}.fmu"
    if not path.exists():
        raise FmuNotBuilt(f"{path} is not built; run `exotwin fmus build`")
    return path


def write_source_fmu(definition: FmuDefinition, root: Path) -> Path:
    """Lay out the unpacked source FMU under root/<Model>; returns that folder."""
    unzipdir = root / definition.model_name
    if unzipdir.exists():
        shutil.rmtree(unzipdir)
    sources = unzipdir / "sources"
    sources.mkdir(parents=True)
    (unzipdir / "modelDescription.xml").write_text(definition.model_description())
    (sources / "buildDescription.xml").write_text(definition.build_description())
    (sources / "model_variables.h").write_text(definition.c_header())
    for name in SHARED_SOURCES:
        shutil.copy(C_DIR / name, sources / name)
    shutil.copy(C_DIR / definition.source_dir / "model.c", sources / "model.c")
    if definition.firmware is not None:
        # a virtual device: the plant above, the firmware, and the plant's
        # binding to the firmware (its sensors and actuators)
        shutil.copytree(C_DIR / "firmware", sources / "firmware")
        shutil.copy(C_DIR / "virtual_device.c", sources / "virtual_device.c")
        shutil.copy(C_DIR / definition.source_dir / "device_io.c", sources / "device_io.c")
    return unzipdir


def _zip(unzipdir: Path, target: Path) -> None:
    tmp = target.with_suffix(".fmu.part")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for path in sorted(unzipdir.rglob("*")):
            if path.is_file():
                zf.write(path, path.relative_to(unzipdir).as_posix())
    tmp.replace(target)  # never leave a half-written FMU where importers look


def build_fmu(definition: FmuDefinition, out_dir: Path | None = None) -> Path:
    """Compile one FMU; returns the path of the .fmu."""
    from fmpy.build import build_platform_binary

    out_dir = out_dir or fmu_dir()
    work = out_dir / "src"
    unzipdir = write_source_fmu(definition, work)
    cmake_dir = out_dir / "cmake" / definition.model_name
    if cmake_dir.exists():
        shutil.rmtree(cmake_dir)
    cmake_dir.mkdir(parents=True)
    build_platform_binary(unzipdir, build_dir=cmake_dir, all_warnings=True)
    target = out_dir / f"{definition.model_name}.fmu"
    _zip(unzipdir, target)
    return target


def build_all(out_dir: Path | None = None) -> list[Path]:
    from fmus import elbow, knee_ankle, sit_to_stand
    from fmus.devices import DEVICES

    plants = [d.fmu_definition(d.default_parameters()) for d in DEVICES.values()]
    virtual_devices = [elbow.device_definition(), knee_ankle.device_definition(),
                       sit_to_stand.device_definition()]
    return ([build_fmu(definition, out_dir) for definition in plants + virtual_devices]
            + [build_library(name, out_dir) for name in LIBRARIES])


# Shared libraries of firmware C the Python side runs directly (not FMUs): name → sources
# under fmus/c/. The wearer replay runs the simulated wearer's law open loop on a recorded
# session (sessions/identification/).
LIBRARIES = {"wearer_replay": ("identification/wearer_replay.c", "firmware/wearer.c")}


def library_path(name: str) -> Path:
    path = fmu_dir() / "lib" / f"{name}.so"
    if not path.exists():
        raise FmuNotBuilt(f"{path} is not built; run `exotwin fmus build`")
    return path


def build_library(name: str, out_dir: Path | None = None) -> Path:
    """Compile one of LIBRARIES with the system C compiler; returns its path."""
    import subprocess

    target = (out_dir or fmu_dir()) / "lib" / f"{name}.so"
    target.parent.mkdir(parents=True, exist_ok=True)
    part = target.with_suffix(".so.part")
    subprocess.run([os.environ.get("CC", "cc"), "-O2", "-shared", "-fPIC", "-Wall", "-Wextra",
                    "-o", str(part), *(str(C_DIR / s) for s in LIBRARIES[name]), "-lm"],
                   check=True)
    part.replace(target)  # never leave a half-written library where importers look
    return target
