"""PlatformIO manifests: library.json of the Arduino library that ``climbgen --arduino`` writes
(framework arduino, beside library.properties; ports/avr/library.json in the tree) and
library.json at the tree root (the register-level Cortex-M port, no framework).

Checked against the rules of PlatformIO's manifest schema and build options (name, version,
keywords, frameworks/platforms, examples, headers, build.srcDir/includeDir/srcFilter/flags),
then built the way PlatformIO's library builder would (srcFilter selects the sources, flags and
include directories relative to the library) with the cross compilers, warnings as errors.
With the ``platformio`` package installed (test extra), its own manifest parser and schema
validate both files and its packer (``pio pkg pack``, offline) packs both libraries.
"""

from __future__ import annotations

import glob
import json
import os
import re
import tarfile
from pathlib import Path
from typing import Any

import pytest

from climbgen.codegen import render

import fwbuild
from conftest import IN_CI, need_tool

pytestmark = pytest.mark.toolchain  # PlatformIO

NAME_RE = re.compile(r"^[^:;/,@<>]+$")
KEYWORD_RE = re.compile(r"^[a-z\d\-_+. ]+$")
FRAMEWORK_RE = re.compile(r"^([a-z\d\-_]+|\*)$")
SEMVER_RE = re.compile(r"^\d+\.\d+\.\d+([-+][0-9A-Za-z.-]+)?$")
BUILD_KEYS = {"flags", "unflags", "includeDir", "srcDir", "srcFilter", "extraScript",
              "libArchive", "libLDFMode", "libCompatMode", "builder"}
FILTER_RE = re.compile(r"(\+|-)<([^>]+)>")
#: library (the Arduino library's root, the tree's root) -> (framework, platform)
MANIFESTS = {"arduino": ("arduino", "atmelavr"), "tree": (None, "ststm32")}


def manifest(lib: Path) -> dict[str, Any]:
    obj = json.loads((lib / "library.json").read_text(encoding="utf-8"))
    obj.pop("_generated")
    return obj


def _as_list(value: Any) -> list[str]:
    return [value] if isinstance(value, str) else list(value)


def src_files(lib: Path, build: dict[str, Any]) -> list[str]:
    """The C sources PlatformIO compiles: fs.match_src_files semantics (recursive globs)."""
    src = lib / build.get("srcDir", "src")
    result: set[str] = set()
    for action, pattern in FILTER_RE.findall(" ".join(_as_list(build.get("srcFilter",
                                                                          "+<*>")))):
        found = set()
        for item in glob.glob(os.path.join(glob.escape(str(src)), pattern), recursive=True):
            paths = [Path(item)] if not os.path.isdir(item) else \
                [p for p in Path(item).rglob("*") if p.is_file()]
            found |= {p.relative_to(src).as_posix() for p in paths}
        result = result | found if action == "+" else result - found
    return sorted(p for p in result if p.endswith((".c", ".cpp", ".S")))


def violations(lib: Path, framework: str | None, platform: str) -> list[str]:
    """Every way a library.json breaks the manifest rules (empty: it passes)."""
    m = manifest(lib)
    bad = [f"missing {k}" for k in ("name", "version", "description") if k not in m]
    if not NAME_RE.match(m.get("name", "")) or len(m.get("name", "")) > 100:
        bad.append(f"name {m.get('name')!r}")
    if not SEMVER_RE.match(m.get("version", "")):
        bad.append(f"version {m.get('version')!r}")
    if not 1 <= len(m.get("description", "")) <= 1000:
        bad.append("description length")
    bad += [f"keyword {k!r}" for k in m.get("keywords", []) if not KEYWORD_RE.match(k)
            or len(k) > 50]
    for field in ("frameworks", "platforms"):
        bad += [f"{field} {v!r}" for v in _as_list(m.get(field, [])) if not FRAMEWORK_RE.match(v)]
    if framework is None and "frameworks" in m:
        bad.append("a framework-less port must not restrict frameworks")
    if framework is not None and framework not in _as_list(m.get("frameworks", [])):
        bad.append(f"frameworks lacks {framework}")
    if platform not in _as_list(m.get("platforms", [])):
        bad.append(f"platforms lacks {platform}")
    bad += [f"author {a}" for a in m.get("authors", []) if not a.get("name")]
    for ex in m.get("examples", []):
        bad += [f"example file {ex['base']}/{f}" for f in ex["files"]
                if not (lib / ex["base"] / f).is_file()]
    build = m.get("build", {})
    bad += [f"unknown build key {k}" for k in set(build) - BUILD_KEYS]
    if build.get("libCompatMode", "soft") not in ("off", "soft", "strict"):
        bad.append("libCompatMode")
    if not all(FILTER_RE.fullmatch(p) for p in _as_list(build.get("srcFilter", []))):
        bad.append("srcFilter pattern")
    inc = lib / build.get("includeDir", build.get("srcDir", "src"))
    bad += [f"header {h} not in the include dir" for h in _as_list(m.get("headers", []))
            if not any((d / h).is_file() for d in (inc, *include_dirs(lib, build)))]
    if not src_files(lib, build):
        bad.append("srcFilter selects no source")
    return bad


def include_dirs(lib: Path, build: dict[str, Any]) -> list[Path]:
    """-I of build.flags, relative to the library (PlatformIO runs them in the library dir)."""
    out = []
    flags = " ".join(_as_list(build.get("flags", [])))
    for d in re.findall(r"-I\s*(\S+)", flags):
        out.append(lib / d)
    return out


@pytest.fixture(scope="module")
def libraries(tree: tuple[Path, dict[str, Any]],
              tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Each manifest's library directory (see MANIFESTS)."""
    return {"arduino": fwbuild.cached_library(tmp_path_factory), "tree": tree[0]}


@pytest.mark.parametrize("where", sorted(MANIFESTS))
def test_manifest_follows_the_schema_rules(tree: tuple[Path, dict[str, Any]],
                                           libraries: dict[str, Path], where: str) -> None:
    _, data = tree
    lib = libraries[where]
    framework, platform = MANIFESTS[where]
    assert violations(lib, framework, platform) == []
    assert manifest(lib)["version"] == data["climbgen_version"]


def test_manifest_check_can_fail(libraries: dict[str, Path], tmp_path: Path) -> None:
    lib = tmp_path / "lib"
    lib.mkdir()
    src = libraries["arduino"]
    for name in ("src", "examples"):
        (lib / name).symlink_to(src / name)
    good = json.loads((src / "library.json").read_text())
    for change, needle in (({"version": "1"}, "version"), ({"name": "a/b"}, "name"),
                           ({"frameworks": ["Arduino!"]}, "frameworks"),
                           ({"keywords": ["Motor"]}, "keyword"),
                           ({"build": {"srcFilter": ["*.c"]}}, "srcFilter"),
                           ({"build": {"srcFilter": ["+<nothing*.c>"]}}, "no source"),
                           ({"build": {"srcDir": "src", "bogus": 1}}, "unknown build key"),
                           ({"headers": ["absent.h"]}, "absent.h")):
        (lib / "library.json").write_text(json.dumps({**good, **change}))
        assert any(needle in v for v in violations(lib, "arduino", "atmelavr")), change


def _compile(lib: Path, cc: list[str], tmp_path: Path) -> list[str]:
    build = manifest(lib)["build"]
    srcs = src_files(lib, build)
    flags = [f for f in _as_list(build["flags"]) if not f.startswith("-I")]
    incs = [f"-I{d}" for d in [lib / build.get("includeDir", build["srcDir"]),
                               *include_dirs(lib, build)]]
    for s in srcs:
        fwbuild.run([*cc, "-std=c99", *flags, "-Werror", *incs, "-c",
                     str(lib / build["srcDir"] / s), "-o", str(tmp_path / (Path(s).stem + ".o"))])
    return srcs


def test_avr_manifest_builds_the_library(tree: tuple[Path, dict[str, Any]],
                                         libraries: dict[str, Path], tmp_path: Path) -> None:
    _, data = tree
    need_tool("avr-gcc")
    srcs = _compile(libraries["arduino"],
                    ["avr-gcc", "-mmcu=atmega328p", "-DF_CPU=16000000L", "-Os"], tmp_path)
    assert set(srcs) == {*data["firmware"]["core_sources"], "hal_avr.c"}


def test_cortex_manifest_builds_the_port(tree: tuple[Path, dict[str, Any]],
                                         tmp_path: Path) -> None:
    path, data = tree
    need_tool("arm-none-eabi-gcc")
    srcs = _compile(path, ["arm-none-eabi-gcc", "-mcpu=cortex-m4", "-mthumb",
                                           "-DCLIMBGEN_STM32_F4", "-Os"], tmp_path)
    assert set(srcs) == {*data["firmware"]["core_sources"], "ports/cortex-m/hal_stm32.c",
                         "ports/cortex-m/startup.c"}


def _platformio() -> Any:
    try:
        import platformio.package.pack as pack  # noqa: PLC0415
    except ImportError:
        if IN_CI:
            pytest.fail("the platformio package (test extra) is required in CI")
        pytest.skip("platformio not installed")
    return pack


@pytest.mark.parametrize("where", sorted(MANIFESTS))
def test_platformio_parses_and_packs_offline(libraries: dict[str, Path], tmp_path: Path,
                                             where: str) -> None:
    """PlatformIO's own parser, schema and packer (no network: no license field to look up)."""
    pack = _platformio()
    from platformio.package.manifest.parser import ManifestParserFactory  # noqa: PLC0415
    from platformio.package.manifest.schema import ManifestSchema  # noqa: PLC0415

    lib = libraries[where]
    parsed = ManifestParserFactory.new_from_dir(str(lib)).as_dict()
    loaded = ManifestSchema().load_manifest(parsed)
    assert loaded["name"] == manifest(lib)["name"]
    tarball = Path(pack.PackagePacker(str(lib)).pack(str(tmp_path)))
    with tarfile.open(tarball) as tar:
        names = set(tar.getnames())
    assert "library.json" in names
    build = manifest(lib)["build"]
    assert {str(Path(build["srcDir"]) / s).removeprefix("./") for s in
            src_files(lib, build)} <= names
    assert render.HASH_TAG in json.loads(tar_read(tarball, "library.json"))["_generated"]


def tar_read(tarball: Path, name: str) -> str:
    with tarfile.open(tarball) as tar:
        member = tar.extractfile(name)
        assert member is not None
        return member.read().decode()
