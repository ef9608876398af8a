"""robot.toml [stm32.<family>]: the Cortex-M port's timers and pins.

The defaults reproduce the mapping climbgen had before the keys existed; a bad timer or pin is
one line naming the key, the value and the allowed set (exit 2, nothing written); a non-default
mapping builds with arm-none-eabi-gcc for every family under the strict warning set, and its
register setup, observed on QEMU (hal_stm32.c against a stand-in stm32.h whose registers live in
RAM at the parts' addresses), enables, configures and drives exactly the chosen peripherals.
Register addresses and bit positions here are restated from the reference manuals (RM0444,
RM0008, RM0383), independent of the generator's tables.
"""

from __future__ import annotations

import re
import shutil
import tomllib
from pathlib import Path
from typing import Any

import pytest

import fwbuild
from conftest import need_tool, run_cli
from climbgen.codegen import config, config_keys, stm32_map
from climbgen.sim.pil import targets

CROSS = Path(__file__).resolve().parent / "cross"
BASE = """
[axes.left]
A = 159.0
B = 11.0
counts_per_rev = 1200
[axes.right]
A = 260.0
B = 13.0
counts_per_rev = 1200
"""
#: A mapping away from every default: other PWM timers, TIM1 as an encoder, other pins.
REMAP = BASE + """
[stm32.G0]
pwm_timer = "TIM2"
[stm32.G0.axes.left]
pwm_pin = "PA15"
encoder_timer = "TIM1"
encoder_pins = ["PA8", "PA9"]
dir_pins = ["PB0", "PB1"]
[stm32.G0.axes.right]
pwm_pin = "PB3"
encoder_timer = "TIM3"
encoder_pins = ["PB4", "PB5"]
dir_pins = ["PA4", "PB8"]
[stm32.F1]
pwm_timer = "TIM4"
[stm32.F1.axes.left]
pwm_pin = "PB7"
encoder_timer = "TIM1"
dir_pins = ["PA4", "PA5"]
[stm32.F1.axes.right]
pwm_pin = "PB6"
encoder_timer = "TIM3"
dir_pins = ["PB10", "PA12"]
[stm32.F4]
pwm_timer = "TIM3"
[stm32.F4.axes.left]
pwm_pin = "PB4"
encoder_timer = "TIM1"
encoder_pins = ["PA8", "PA9"]
dir_pins = ["PA4", "PB10"]
[stm32.F4.axes.right]
pwm_pin = "PB1"
encoder_timer = "TIM2"
encoder_pins = ["PA5", "PB3"]
dir_pins = ["PB12", "PB13"]
"""

# ---- the parts, from the reference manuals ----
TIMERS = {"G0": {"TIM1": 0x40012C00, "TIM2": 0x40000000, "TIM3": 0x40000400},
          "F1": {"TIM1": 0x40012C00, "TIM2": 0x40000000, "TIM3": 0x40000400,
                 "TIM4": 0x40000800},
          "F4": {"TIM1": 0x40010000, "TIM2": 0x40000000, "TIM3": 0x40000400,
                 "TIM4": 0x40000800, "TIM5": 0x40000C00}}
GPIO = {"G0": {"A": 0x50000000, "B": 0x50000400}, "F1": {"A": 0x40010800, "B": 0x40010C00},
        "F4": {"A": 0x40020000, "B": 0x40020400}}
#: (register address, bit) of each timer's and GPIO port's clock enable
RCC_EN = {
    "G0": {"TIM1": (0x40021040, 11), "TIM2": (0x4002103C, 0), "TIM3": (0x4002103C, 1),
           "A": (0x40021034, 0), "B": (0x40021034, 1)},
    "F1": {"TIM1": (0x40021018, 11), "TIM2": (0x4002101C, 0), "TIM3": (0x4002101C, 1),
           "TIM4": (0x4002101C, 2), "A": (0x40021018, 2), "B": (0x40021018, 3)},
    "F4": {"TIM1": (0x40023844, 0), "TIM2": (0x40023840, 0), "TIM3": (0x40023840, 1),
           "TIM4": (0x40023840, 2), "TIM5": (0x40023840, 3), "A": (0x40023830, 0),
           "B": (0x40023830, 1)},
}
#: GPIO alternate function of each timer's channels (F1: none, fixed mapping)
AF = {"G0": {"TIM1": 2, "TIM2": 2, "TIM3": 1},
      "F4": {"TIM1": 1, "TIM2": 1, "TIM3": 2, "TIM4": 2, "TIM5": 2}}
CR1, SMCR, CCMR1, CCMR2, CCER, CNT, PSC, ARR, CCR1, BDTR = (
    0x00, 0x08, 0x18, 0x1C, 0x20, 0x24, 0x28, 0x2C, 0x34, 0x44)


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_defaults_are_the_mapping_before_the_keys() -> None:
    maps = {m.family: m for m in config.paper_robot().stm32}
    assert [(a.pwm_pin, a.encoder_timer, a.encoder_pins, a.dir_pins) for a in maps["F4"].axes] \
        == [("PA8", "TIM5", ("PA0", "PA1"), ("PB12", "PB13")),
            ("PA9", "TIM3", ("PA6", "PA7"), ("PB14", "PB15"))]
    four = config.load(fwbuild.ROOT / "codegen" / "samples" / "four_wheels.toml")
    f4 = next(m for m in four.stm32 if m.family == "F4")
    assert [a.encoder_timer for a in f4.axes] == ["TIM5", "TIM3", "TIM4", "TIM2"]
    assert [a.pwm_channel for a in f4.axes] == [1, 2, 3, 4]
    assert f4.axes[3].encoder_pins == ("PA15", "PB3") and f4.axes[3].dir_pins == ("PB8", "PB9")
    assert [m.family for m in four.stm32] == ["F4"]          # G0 and F1 drive fewer axes


BAD = {
    "pwm pin of another timer": ('[stm32.F4.axes.left]\npwm_pin = "PA7"\n',
                                 "stm32.F4.axes.left.pwm_pin = 'PA7': not a TIM1 channel pin on "
                                 "F4 (allowed: PA8, PA9, PA10, PA11)"),
    "timer the family lacks": ('[stm32.G0]\npwm_timer = "TIM4"\n',
                               "stm32.G0.pwm_timer = 'TIM4': not a timer of G0 (allowed: TIM1, "
                               "TIM2, TIM3)"),
    "encoder on the pwm timer": ('[stm32.F1.axes.right]\nencoder_timer = "TIM1"\n',
                                 "stm32.F1.axes.right.encoder_timer = 'TIM1': not an encoder "
                                 "timer on F1 besides pwm_timer TIM1 (allowed: TIM2, TIM3, TIM4)"),
    "encoder timer twice": ('[stm32.F1.axes.right]\nencoder_timer = "TIM2"\n',
                            "stm32.F1.axes.right.encoder_timer = 'TIM2': TIM2 already counts "
                            "axis left"),
    "encoder pins swapped": ('[stm32.F4.axes.left]\nencoder_pins = ["PA1", "PA0"]\n',
                             "stm32.F4.axes.left.encoder_pins[0] = 'PA1': not a TIM5 CH1 pin on "
                             "F4 (allowed: PA0)"),
    "pin the part lacks": ('[stm32.F4.axes.left]\ndir_pins = ["PB11", "PB10"]\n',
                           "stm32.F4.axes.left.dir_pins[0] = 'PB11': PB11 is not a GPIO pin of "
                           "the F4 part"),
    "reserved pin": ('[stm32.F1.axes.left]\ndir_pins = ["PA2", "PB10"]\n',
                     "stm32.F1.axes.left.dir_pins[0] = 'PA2': PA2 is reserved on F1: the log "
                     "UART's TX (USART2)"),
    "pin used twice": ('[stm32.G0.axes.right]\ndir_pins = ["PB12", "PB10"]\n',
                       "stm32.G0.axes.right.dir_pins[0] = 'PB12': PB12 is already used by "
                       "stm32.G0.axes.left.dir_pins[0]"),
    "channel used twice": ('[stm32.G0]\npwm_timer = "TIM2"\n[stm32.G0.axes.right]\n'
                           'pwm_pin = "PA15"\nencoder_timer = "TIM1"\n',
                           "stm32.G0.axes.right.pwm_pin = 'PA15': TIM2 CH1 already drives axis "
                           "left"),
    "unknown axis": ('[stm32.F4.axes.lft]\npwm_pin = "PA8"\n',
                     "stm32.F4.axes.lft = {'pwm_pin': 'PA8'}: unknown key (known: left, right)"),
    "unknown family": ('[stm32.H7]\npwm_timer = "TIM1"\n',
                       "stm32.H7 = {'pwm_timer': 'TIM1'}: unknown key (known: G0, F1, F4)"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_mapping_is_one_line_exit_2_nothing_written(case: str, tmp_path: Path) -> None:
    extra, message = BAD[case]
    toml = _write(tmp_path / "robot.toml", BASE + extra)
    out = tmp_path / "fw"
    proc = run_cli("--config", str(toml), "--out", str(out))
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr
    assert not out.exists()


def test_family_left_out_of_the_tree_refuses_its_table() -> None:
    data = tomllib.loads((fwbuild.ROOT / "codegen" / "samples" / "four_wheels.toml").read_text())
    data["stm32"] = {"G0": {"pwm_timer": "TIM1"}}
    with pytest.raises(config.ConfigError, match="stm32.G0 .*drives at most 2 axes"):
        config.from_mapping(data)


def _tree(tmp_path_factory: pytest.TempPathFactory, key: str, toml: str) -> tuple[Path, Any]:
    spec = config.loads(toml, f"{key}.toml")
    return fwbuild.cached_tree(tmp_path_factory, f"stm32-{key}", fwbuild.design(spec))


@pytest.fixture(scope="module")
def remap(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Any]:
    return _tree(tmp_path_factory, "remap", REMAP)


@pytest.fixture(scope="module")
def default(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Any]:
    return _tree(tmp_path_factory, "default", BASE)


@pytest.mark.toolchain
def test_remapped_port_builds_for_every_family(remap: tuple[Path, Any], tmp_path: Path) -> None:
    need_tool("arm-none-eabi-gcc")
    tree, data = remap
    work = tmp_path / "build dir"
    shutil.copytree(tree, work)
    fwbuild.run(["make", "-s", "-C", str(work), "cortex-m", "BUILD=out"], timeout=300)
    for t in data["firmware"]["ports"]["cortex_m"]["targets"]:
        elf = work / "out" / "cortex-m" / t["name"] / "climbgen.elf"
        assert elf.stat().st_size > 0, t["name"]
    header = (tree / "ports" / "cortex-m" / "stm32_port.h").read_text()
    assert "#define STM32_PWM_TIM STM32_TIM3" in header          # F4
    assert "#define STM32_PWM_TIM STM32_TIM4" in header          # F1
    assert "#define STM32_PWM_TIM STM32_TIM2" in header          # G0


def _stand_in_stm32_h(tree: Path, dest: Path) -> None:
    """The generated stm32.h with its registers in RAM: every STM32_REG(addr) and timer base
    goes through stm32_mock_reg(addr) (tests/cross/stm32_regs_main.c)."""
    text = (tree / "ports" / "cortex-m" / "stm32.h").read_text()
    text, n = re.subn(r"#define STM32_REG\(addr\) .*",
                      "volatile uint32_t *stm32_mock_reg(uint32_t addr);\n"
                      "#define STM32_REG(addr) (*stm32_mock_reg(addr))", text)
    assert n == 1
    text, n = re.subn(r"\(\(stm32_tim_t \*\)\(uintptr_t\)(0x[0-9A-F]+UL)\)",
                      r"((stm32_tim_t *)(void *)stm32_mock_reg(\1))", text)
    assert n >= 10
    (dest / "stm32.h").write_text(text)


def _run_on_qemu(tree: Path, family: str, tmp_path: Path) -> tuple[dict[str, dict[int, int]],
                                                                    dict[int, int]]:
    """Registers written per phase (init, axis0, ...) and the counter each axis read."""
    stand_in = tmp_path / f"stand-in {family}"
    stand_in.mkdir()
    _stand_in_stm32_h(tree, stand_in)
    port = tree / "ports" / "cortex-m"
    shutil.copy(port / "hal_stm32.c", stand_in)      # its #include "stm32.h": the stand-in
    t = targets.TARGETS["m3"]                         # QEMU mps2-an385, semihosting
    out = targets.run_c(t, [stand_in / "hal_stm32.c", CROSS / "stm32_regs_main.c",
                            CROSS / "main.c"], tmp_path / f"build {family}",
                        include=[stand_in, port, tree],
                        defines=[f"-DCLIMBGEN_STM32_{family}", "-DCLIMBGEN_STM32_IN_CUBE"],
                        opt="-O1")
    assert "UNMAPPED" not in out and "HASH 00000000" in out, out
    regs: dict[str, dict[int, int]] = {}
    counts = {}
    for line in out.splitlines():
        f = line.split()
        if f[:1] == ["REG"]:
            regs.setdefault(f[1], {})[int(f[2], 16)] = int(f[3], 16)
        elif f[:1] == ["COUNT"]:
            counts[int(f[1])] = int(f[2])
    return regs, counts


def _check_registers(family: str, m: dict[str, Any], target: dict[str, Any], pwm_top: int,
                     regs: dict[str, dict[int, int]], counts: dict[int, int]) -> None:
    init = regs["init"]

    def reg(addr: int, phase: dict[int, int] = init) -> int:
        return phase.get(addr, 0)

    used = {m["pwm_timer"], *(a["enc_timer"] for a in m["axes"])}
    pins = [(a["pwm_pin"], "af", m["pwm_timer"]) for a in m["axes"]]
    for a in m["axes"]:
        pins += [(a["enc_pins"].split("/")[0], "enc", a["enc_timer"]),
                 (a["enc_pins"].split("/")[1], "enc", a["enc_timer"]),
                 (a["in1_pin"], "out", None), (a["in2_pin"], "out", None)]
    ports = {"A"} | {p[1] for p, _, _ in pins}
    for name, (addr, bit) in RCC_EN[family].items():
        expect = name in used or name in ports
        assert bool(reg(addr) >> bit & 1) == expect, (family, name)
    for name, base in TIMERS[family].items():
        if name not in used:                          # a timer the mapping does not use
            assert all(reg(base + off) == 0 for off in range(0, 0x48, 4)), (family, name)
    for i, a in enumerate(m["axes"]):
        tim = TIMERS[family][a["enc_timer"]]
        assert reg(tim + SMCR) == 3 and reg(tim + ARR) == 0xFFFF and reg(tim + CR1) == 1
        assert reg(tim + CCMR1) & 0x0303 == 0x0101    # CC1S = TI1, CC2S = TI2
        assert counts[i] == 1000 + int(a["enc_timer"][3:]), (family, i)
    pwm = TIMERS[family][m["pwm_timer"]]
    channels = [a["pwm_channel"] for a in m["axes"]]
    assert reg(pwm + ARR) == pwm_top and reg(pwm + PSC) == target["pwm"]["psc"]
    assert reg(pwm + CR1) == 0x81 and reg(pwm + CCER) == sum(1 << 4 * (c - 1) for c in channels)
    assert reg(pwm + BDTR) == (0x8000 if m["pwm_timer"] == "TIM1" else 0)
    for c in channels:                                # forced low (100) until enabled
        ccmr = pwm + (CCMR1 if c <= 2 else CCMR2)
        assert reg(ccmr) >> (4 if c % 2 else 12) & 7 == 4, (family, c)
    for pin, kind, timer in pins:
        port, n = GPIO[family][pin[1]], int(pin[2:])
        if family == "F1":
            cr = port + (0 if n < 8 else 4)
            nibble = reg(cr) >> 4 * (n % 8) & 0xF
            assert nibble == {"af": 0xB, "enc": 0x8, "out": 0x2}[kind], (family, pin)
            assert bool(reg(port + 0x0C) >> n & 1) == (kind == "enc"), (family, pin)  # ODR
        else:
            assert reg(port) >> 2 * n & 3 == (1 if kind == "out" else 2), (family, pin)  # MODER
            assert reg(port + 0x0C) >> 2 * n & 3 == (1 if kind == "enc" else 0), (family, pin)
            if timer is not None:
                afr = port + (0x20 if n < 8 else 0x24)
                assert reg(afr) >> 4 * (n % 8) & 0xF == AF[family][timer], (family, pin)
    bsrr = 0x10 if family == "F1" else 0x18
    for i, a in enumerate(m["axes"]):
        phase = regs[f"axis{i}"]
        c = a["pwm_channel"]
        assert reg(pwm + CCR1 + 4 * (c - 1), phase) == 100 + i, (family, i)
        ccmr = pwm + (CCMR1 if c <= 2 else CCMR2)
        assert reg(ccmr, phase) >> (4 if c % 2 else 12) & 7 == 6, (family, i)  # PWM mode 1
        set_in1 = 1 << a["in1_num"]                   # IN1 = 1: set; IN2 = 0: reset (bit + 16)
        reset_in2 = 1 << (a["in2_num"] + 16)
        p1, p2 = GPIO[family][a["in1_port"]] + bsrr, GPIO[family][a["in2_port"]] + bsrr
        if p1 == p2:
            assert reg(p1, phase) == set_in1 | reset_in2, (family, i)
        else:
            assert (reg(p1, phase), reg(p2, phase)) == (set_in1, reset_in2), (family, i)


@pytest.mark.toolchain
@pytest.mark.parametrize("which", ["remap", "default"])
def test_register_setup_matches_the_mapping_on_qemu(which: str, request: pytest.FixtureRequest,
                                                     tmp_path: Path) -> None:
    need_tool("arm-none-eabi-gcc")
    need_tool("qemu-system-arm")
    tree, data = request.getfixturevalue(which)
    for t in data["firmware"]["ports"]["cortex_m"]["targets"]:
        regs, counts = _run_on_qemu(tree, t["family"], tmp_path)
        _check_registers(t["family"], t["map"], t, data["pwm_top"], regs, counts)


def test_documented_keys_match_the_parser() -> None:
    """README's generated [stm32] table (tests/test_config_keys.py checks it is current) has a
    row for every key the parser knows."""
    readme = (fwbuild.ROOT / "README.md").read_text()
    for key in config_keys.names("stm32"):
        assert key == "axes" or f"`stm32.<family>.{key}`" in readme, key
    for key in config_keys.names("stm32_axis"):
        assert f"`stm32.<family>.axes.<name>.{key}`" in readme, key
