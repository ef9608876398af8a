"""``climbgen --plots``: four PNGs, byte-identical between runs, linked from REPORT.md, and
protected like every generated file (an edited plot is not overwritten without --force)."""

from __future__ import annotations

from pathlib import Path

import pytest

from climbgen import cli
from climbgen.codegen import loop_plots, png_banner

pytestmark = pytest.mark.slow  # renders every plot with matplotlib


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, bytes]]:
    """Generate with --plots twice into one directory (the second run replaces generated
    PNGs without --force); returns the directory and the first run's plots."""
    out = tmp_path_factory.mktemp("plots") / "fw with space"
    assert cli.main(["--pole", "-50", "--out", str(out), "--plots"]) == 0
    first = {rel: (out / rel).read_bytes() for rel in loop_plots.plot_files()}
    assert cli.main(["--pole", "-50", "--out", str(out), "--plots"]) == 0
    return out, first


def test_plots_are_written_and_deterministic(two_runs: tuple[Path, dict[str, bytes]]) -> None:
    out, first = two_runs
    for rel in loop_plots.plot_files():
        a, b = first[rel], (out / rel).read_bytes()
        assert a.startswith(png_banner.SIGNATURE) and len(a) > 10_000
        assert a == b, rel
        recorded, actual = png_banner.hashes(a)
        assert recorded == actual
        assert b"Software" not in a and b"matplotlib" not in a


def test_report_links_the_plots(two_runs: tuple[Path, dict[str, bytes]]) -> None:
    report = (two_runs[0] / "REPORT.md").read_text()
    for rel in loop_plots.plot_files():
        assert f"]({rel})" in report


def test_edited_plot_is_not_overwritten(two_runs: tuple[Path, dict[str, bytes]],
                                        capsys) -> None:
    out = two_runs[0]
    png = out / "plots" / "bode.png"
    data = bytearray(png.read_bytes())
    data[-20] ^= 0xFF
    png.write_bytes(bytes(data))
    capsys.readouterr()
    assert cli.main(["--pole", "-50", "--out", str(out), "--plots"]) == cli.EXIT_OUTPUT
    err = capsys.readouterr().err
    assert "plots/bode.png was edited by hand" in err and err.count("\n") == 1
    assert png.read_bytes() == bytes(data)            # nothing overwritten
    # without --plots the (edited) stale plot is refused too; with --force it goes away
    assert cli.main(["--pole", "-50", "--out", str(out), "--force"]) == 0
    assert not png.exists()


def test_without_plots_no_png_and_no_link(tmp_path: Path) -> None:
    assert cli.main(["--pole", "-50", "--out", str(tmp_path / "fw")]) == 0
    assert not (tmp_path / "fw" / "plots").exists()
    assert "plots/bode.png" not in (tmp_path / "fw" / "REPORT.md").read_text()


def test_png_banner_rejects_what_is_not_a_png() -> None:
    assert png_banner.hashes(b"not a png") == (None, "")
    assert png_banner.hashes(png_banner.SIGNATURE + b"\0\0") == (None, "")
