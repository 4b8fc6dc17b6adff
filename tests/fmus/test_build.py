"""The build: validation, incrementality, errors, concurrency, CLI."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from fmus import build
from fmus.build import FmuBuildError, build_fmu, builtin_plants, ensure_fmu, plant_dir
from hil.errors import HilError

REPO = Path(build.__file__).resolve().parent.parent


@pytest.fixture
def plants_copy(tmp_path: Path) -> Path:
    root = tmp_path / "plants"
    shutil.copytree(plant_dir("hovercraft"), root / "hovercraft")
    return root


@pytest.mark.parametrize("version", [2, 3])
def test_fmu_validates(fmu_paths: dict[int, Path], version: int) -> None:
    assert validate_fmu(str(fmu_paths[version])) == []


@pytest.mark.parametrize("version", [2, 3])
def test_fmu_contents(fmu_paths: dict[int, Path], version: int) -> None:
    names = zipfile.ZipFile(fmu_paths[version]).namelist()
    platform = "linux64" if version == 2 else "x86_64-linux"
    assert f"binaries/{platform}/hovercraft.so" in names
    for source in ("sources/model.c", "sources/config.h", f"sources/fmi{version}_shell.c"):
        assert source in names
    assert ("sources/buildDescription.xml" in names) == (version == 3)
    md = read_model_description(str(fmu_paths[version]))
    assert md.coSimulation.modelIdentifier == "hovercraft"
    assert md.coSimulation.canHandleVariableCommunicationStepSize
    assert md.defaultExperiment is not None


def test_parameters_match_params_toml(fmu_paths: dict[int, Path]) -> None:
    import tomllib

    params = tomllib.loads((plant_dir("hovercraft") / "params.toml").read_text())
    md = read_model_description(str(fmu_paths[2]))
    by_name = {v.name: v for v in md.modelVariables}
    for name, entry in params["parameters"].items():
        var = by_name[name]
        assert float(var.start) == entry["value"] and var.unit == entry["unit"]
        assert var.variability == entry.get("variability", "fixed")
    for state, value in params["initial"].items():
        assert float(by_name[f"{state}0"].start) == value


def test_builtin_plants() -> None:
    assert "hovercraft" in builtin_plants()
    with pytest.raises(FmuBuildError):
        plant_dir("no_such_plant")


@pytest.mark.parametrize("version", [2, 3])
def test_incremental(plants_copy: Path, tmp_path: Path, version: int) -> None:
    kw = dict(plants_dir=plants_copy, build_dir=tmp_path / "out")
    path, built = build_fmu("hovercraft", version, **kw)
    assert built and validate_fmu(str(path)) == []
    assert build_fmu("hovercraft", version, **kw) == (path, False)
    old_hash = Path(f"{path}.sha256").read_text()
    params = plants_copy / "hovercraft" / "params.toml"
    params.write_text(params.read_text().replace("value = 2.5\n", "value = 3.5\n", 1))
    assert build_fmu("hovercraft", version, **kw) == (path, True)
    assert Path(f"{path}.sha256").read_text() != old_hash
    mass = {v.name: v for v in read_model_description(str(path)).modelVariables}["m"]
    assert float(mass.start) == 3.5
    assert build_fmu("hovercraft", version, force=True, **kw)[1]


def test_compile_error_names_file(plants_copy: Path, tmp_path: Path) -> None:
    (plants_copy / "hovercraft" / "model.c").write_text("this is not C;\n")
    with pytest.raises(FmuBuildError, match=r"model\.c.*error"):
        ensure_fmu("hovercraft", 2, plants_dir=plants_copy, build_dir=tmp_path / "out")
    assert not (tmp_path / "out" / "fmi2" / "hovercraft.fmu").exists()


def test_compile_error_is_a_hil_error_naming_the_plant(plants_copy: Path, tmp_path: Path) -> None:
    """gcc's failure is a HilError (one message, exit 2 in the CLI) naming the plant folder,
    with gcc's first error in the first line and its first lines below, not the temp paths."""
    model = plants_copy / "hovercraft" / "model.c"
    text = model.read_text()
    bad_line = text.count("\n") + 1
    model.write_text(text + "this is not C;\n")  # a syntax error after the real model
    with pytest.raises(FmuBuildError) as info:
        build_fmu("hovercraft", 3, plants_dir=plants_copy, build_dir=tmp_path / "out")
    assert isinstance(info.value, HilError)
    head, *rest = str(info.value).splitlines()
    assert head.startswith(f"{plants_copy / 'hovercraft'}: gcc failed")
    assert f"model.c:{bad_line}:" in head and "error:" in head
    assert rest and all(line.startswith("  ") for line in rest)
    assert len(rest) <= build.GCC_LINES + 1
    assert ".hovercraft-" not in str(info.value)  # the temporary staging folder is not named
    assert not (tmp_path / "out" / "fmi3" / "hovercraft.fmu").exists()


def test_cli_build_error_is_one_line_and_exit_2() -> None:
    """`hilbench build` with a plant it cannot build: one line on stderr, exit 2, no trace."""
    out = subprocess.run([sys.executable, "-m", "testbench.cli", "build", "no_such_plant"],
                         cwd=REPO, capture_output=True, text=True, timeout=120, check=False)
    assert out.returncode == 2
    assert "Traceback" not in out.stderr
    assert out.stderr.count("\n") == 1 and out.stderr.startswith("hilbench: ")
    assert "no_such_plant: not a plant" in out.stderr


def test_concurrent_builds(plants_copy: Path, tmp_path: Path) -> None:
    code = (
        "import sys; from pathlib import Path; from fmus.build import ensure_fmu; "
        "ensure_fmu('hovercraft', 2, force=True, plants_dir=Path(sys.argv[1]), "
        "build_dir=Path(sys.argv[2]))"
    )
    cmd = [sys.executable, "-c", code, str(plants_copy), str(tmp_path / "out")]
    procs = [subprocess.Popen(cmd, cwd=REPO, stderr=subprocess.PIPE) for _ in range(2)]
    for proc in procs:
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err.decode()
    fmu = tmp_path / "out" / "fmi2" / "hovercraft.fmu"
    assert validate_fmu(str(fmu)) == []
    leftovers = sorted(p.name for p in fmu.parent.iterdir() if p.suffix != ".lock")
    assert leftovers == ["hovercraft.fmu", "hovercraft.fmu.sha256"]  # no temp dirs left


def test_unit_parser() -> None:
    assert build.parse_unit("N.s2/m2") == {"kg": 1, "m": -1}
    assert build.parse_unit("kg.m2") == {"kg": 1, "m": 2}
    assert build.parse_unit("1") == {}
    with pytest.raises(FmuBuildError):
        build.parse_unit("furlong")


def test_cli_reports_up_to_date(capsys: pytest.CaptureFixture[str]) -> None:
    ensure_fmu("hovercraft", 2)
    assert build.main(["hovercraft", "--fmi", "2"]) == 0
    assert "up to date" in capsys.readouterr().out


@pytest.mark.skipif(shutil.which("cmake") is None, reason="needs cmake")
@pytest.mark.parametrize("version", [2, 3])
def test_rebuild_from_sources(fmu_paths: dict[int, Path], tmp_path: Path, version: int) -> None:
    """Another tool (fmpy's CMake build) can rebuild the binary from sources/."""
    from fmpy import extract, simulate_fmu
    from fmpy.build import build_platform_binary

    unzipdir = Path(extract(str(fmu_paths[version]), unzipdir=str(tmp_path / "fmu")))
    shutil.rmtree(unzipdir / "binaries")
    (tmp_path / "cmake").mkdir()
    build_platform_binary(unzipdir, build_dir=tmp_path / "cmake")
    kwargs = dict(stop_time=2.0, start_values={"tau_u": 1.0, "tau_r": 0.2}, output=["x", "psi"])
    rebuilt = simulate_fmu(str(unzipdir), **kwargs)
    original = simulate_fmu(str(fmu_paths[version]), **kwargs)
    assert rebuilt["x"][-1] == original["x"][-1] and rebuilt["psi"][-1] == original["psi"][-1]
