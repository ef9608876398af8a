"""The Arduino library as an output (codegen/arduino_library.py): ``climbgen --arduino DIR`` and
``--arduino-zip FILE``.

The golden tree holds every source once; the library is the tree's own files rearranged
(byte-identical copies), the same bytes on every run, written under the output contract of
climbgen.codegen.output (README "Where the outputs go").  The Arduino builder and PlatformIO checks
of the library are in test_arduino.py and test_platformio.py.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import pytest

from climbgen.codegen import arduino_library, render
from climbgen.sim import arduino

import fwbuild
from fwbuild import climbgen

ROOT = Path(__file__).resolve().parent.parent
GOLDEN = ROOT / "firmware"
SAMPLES = ROOT / "codegen" / "samples"


def snapshot(directory: Path) -> dict[str, bytes]:
    return {p.relative_to(directory).as_posix(): p.read_bytes()
            for p in sorted(directory.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One run of climbgen --out fw --arduino lib/climbgen --arduino-zip climbgen.zip."""
    base = tmp_path_factory.mktemp("arduino layout")
    status, _, err = climbgen("--out", str(base / "fw"), "--arduino",
                              str(base / "lib" / "climbgen"), "--arduino-zip",
                              str(base / "climbgen.zip"))
    assert status == 0, err
    return base


def test_golden_tree_holds_each_source_once() -> None:
    """No mirror in firmware/: no two C files with the same body, nothing under ports/avr/src."""
    bodies: dict[str, str] = {}
    for path in sorted(GOLDEN.rglob("*")):
        if path.suffix in (".c", ".h") and path.is_file():
            body = render.split_banner(path.read_text(encoding="utf-8"))[1]
            assert body not in bodies, f"{path} repeats {bodies.get(body)}"
            bodies[body] = str(path)
    assert len(bodies) >= 20 and not (GOLDEN / "ports" / "avr" / "src").exists()


def test_library_is_the_tree_files_copied(written: Path) -> None:
    """Every library file is a tree file byte for byte; src/ is every top-level source plus the
    AVR port's, the manifests and examples are the port's, and nothing else is in it."""
    tree, lib = snapshot(written / "fw"), snapshot(written / "lib" / "climbgen")
    where = {arduino_library.library_path(rel): rel for rel in tree}
    for rel, data in lib.items():
        assert data == tree[where[rel]], rel
    data = fwbuild.design()["firmware"]
    assert sorted(p for p in lib if p.startswith("src/")) == sorted(
        f"src/{n}" for n in [*data["core_sources"], *data["core_headers"], "hal_avr.c",
                             "avr_port.h"])
    assert {p for p in lib if not p.startswith("src/")} == {
        "library.properties", "library.json", "README.md",
        *(f"examples/{e}/{e}.ino" for e in data["arduino_examples"])}
    assert "ports/avr/main.c" in tree and not any(p.endswith("main.c") for p in lib)


def test_layout_and_zip_are_byte_identical_twice(written: Path, tmp_path: Path) -> None:
    """A second run elsewhere writes the same bytes (the zip too: fixed dates, modes, order)."""
    status, out, err = climbgen("--json", "--arduino", str(tmp_path / "climbgen"),
                                "--arduino-zip", str(tmp_path / "climbgen.zip"))
    assert status == 0, err
    summary = json.loads(out)
    assert summary["out"] is None and summary["files"] == []
    assert summary["arduino_files"] == sorted(snapshot(tmp_path / "climbgen"))
    assert summary["arduino_zip"] == str(tmp_path / "climbgen.zip")
    assert snapshot(tmp_path / "climbgen") == snapshot(written / "lib" / "climbgen")
    assert (tmp_path / "climbgen.zip").read_bytes() == (written / "climbgen.zip").read_bytes()
    assert not (tmp_path / "fw").exists()                 # without --out: only the library


def test_zip_holds_the_library_under_one_folder(written: Path) -> None:
    lib = snapshot(written / "lib" / "climbgen")
    with zipfile.ZipFile(written / "climbgen.zip") as zf:
        infos = zf.infolist()
        files = {i.filename: zf.read(i) for i in infos if not i.is_dir()}
    assert files == {f"climbgen/{rel}": data for rel, data in lib.items()}
    assert {i.date_time for i in infos} == {arduino_library.ZIP_DATE}
    assert [i.filename for i in infos if i.is_dir()][0] == "climbgen/"
    assert arduino_library.zip_state(written / "climbgen.zip") == "generated"


def test_builder_stages_a_tree_as_its_library(written: Path, tmp_path: Path) -> None:
    """climbgen arduino-build takes the library or a generated tree: the same library either way."""
    arduino.stage_library(written / "fw", tmp_path / "from-tree")
    arduino.stage_library(written / "lib" / "climbgen", tmp_path / "from-lib")
    assert snapshot(tmp_path / "from-tree") == snapshot(tmp_path / "from-lib")
    with pytest.raises(arduino.ArduinoBuildError, match="no library.properties"):
        arduino.stage_library(tmp_path, tmp_path / "nothing")


def test_rerun_keeps_user_files_and_removes_stale_generated_ones(written: Path,
                                                                 tmp_path: Path) -> None:
    lib = tmp_path / "climbgen"
    assert climbgen("-q", "--arduino", str(lib))[0] == 0
    inode = lib.stat().st_ino
    (lib / "notes.txt").write_text("mine\n")
    (lib / "src" / "my_board.c").write_text("int board;\n")
    stale = lib / "src" / "old_module.c"                  # a generated file no longer written
    stale.write_bytes((lib / "src" / "encoder.c").read_bytes())
    assert climbgen("-q", "--arduino", str(lib))[0] == 0
    assert lib.stat().st_ino == inode and not stale.exists()
    assert (lib / "notes.txt").read_text() == "mine\n"
    assert (lib / "src" / "my_board.c").read_text() == "int board;\n"


def test_hand_edit_or_foreign_file_is_refused_without_force(tmp_path: Path) -> None:
    """Nothing is written (neither the library nor --out) unless --force."""
    lib = tmp_path / "climbgen"
    assert climbgen("-q", "--arduino", str(lib))[0] == 0
    gpi = lib / "src" / "gpi_controller.c"
    gpi.write_text(gpi.read_text() + "/* my change */\n")
    (lib / "library.properties").write_text("name=mine\n")
    before = snapshot(lib)
    status, _, err = climbgen("--out", str(tmp_path / "fw"), "--arduino", str(lib))
    assert status == 1 and len(err.strip().splitlines()) == 1, err
    assert "--arduino" in err and "src/gpi_controller.c was edited by hand" in err
    assert "library.properties was not generated by climbgen" in err
    assert snapshot(lib) == before and not (tmp_path / "fw").exists()
    assert climbgen("-q", "--arduino", str(lib), "--force")[0] == 0
    assert "my change" not in gpi.read_text()


def test_zip_over_a_users_file_is_refused_without_force(tmp_path: Path) -> None:
    target = tmp_path / "climbgen.zip"
    target.write_bytes(b"my own archive\n")
    status, _, err = climbgen("--arduino-zip", str(target))
    assert status == 1 and "--arduino-zip" in err and "did not write" in err, err
    assert target.read_bytes() == b"my own archive\n"
    assert climbgen("-q", "--arduino-zip", str(target), "--force")[0] == 0
    assert arduino_library.zip_state(target) == "generated"
    with zipfile.ZipFile(target) as zf:            # a climbgen zip whose entries were changed
        entries = {i: zf.read(i) for i in zf.infolist()}
        comment = zf.comment
    with zipfile.ZipFile(target, "w") as zf:
        for info, data in entries.items():
            zf.writestr(info, data + b"x" if info.filename.endswith(".c") else data)
        zf.comment = comment
    assert arduino_library.zip_state(target) == "edited"
    status, _, err = climbgen("--arduino-zip", str(target))
    assert status == 1 and "recorded hash" in err, err
    status, _, err = climbgen("--arduino-zip", str(tmp_path))      # a directory: bad input
    assert status == 2 and "--arduino-zip" in err and "is a directory" in err, err


@pytest.mark.parametrize("args,needle", [
    (("--out", "fw", "--arduino", "fw/arduino"), "--arduino = 'fw/arduino': overlaps --out"),
    (("--out", "fw/lib", "--arduino", "fw"), "overlaps --out"),
    (("--out", "fw", "--arduino", "fw"), "overlaps --out"),
    (("--arduino", "lib", "--plots"), "--plots = None: needs --out"),
    (("--config", str(SAMPLES / "four_wheels.toml"), "--arduino", "lib"),
     "drives at most 2 axes; the robot has 4"),
])
def test_bad_combinations_exit_2_and_write_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                   args: tuple[str, ...], needle: str) -> None:
    monkeypatch.chdir(tmp_path)
    status, _, err = climbgen(*args)
    assert status == 2 and needle in err and len(err.strip().splitlines()) == 1, err
    assert list(tmp_path.iterdir()) == []


def test_a_file_where_the_library_goes_is_an_output_error(tmp_path: Path) -> None:
    (tmp_path / "climbgen").write_text("a file\n")
    status, _, err = climbgen("--arduino", str(tmp_path / "climbgen"))
    assert status == 1 and "--arduino" in err and "not a directory" in err, err
    assert (tmp_path / "climbgen").read_text() == "a file\n"
