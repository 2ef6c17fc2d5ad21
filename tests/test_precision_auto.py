"""precision auto: bf16 only where the CPU has bf16 units (its flags say so), fp32 where
bf16 would be emulated; the run's first stderr line says which and why."""
from __future__ import annotations

import pytest

import methods.precision as precision
from bench.cli import main as cli


@pytest.mark.parametrize("flags, expected, why", [
    ({"avx2", "fma", "avx512f"}, "fp32", "no bf16 unit"),  # AVX-512 without BF16 (or a Zen 3): emulated
    ({"avx2", "avx512f", "avx512_bf16"}, "bf16", "avx512_bf16"),
    ({"avx2", "amx_bf16", "amx_tile"}, "bf16", "amx_bf16"),
])
def test_auto_reads_the_cpu_flags(monkeypatch, flags, expected, why):
    monkeypatch.setattr(precision, "cpu_flags", lambda path="/proc/cpuinfo": flags)
    assert precision.resolve_precision("auto", "cpu") == expected
    resolved, reason = precision.describe_precision("auto", "cpu")
    assert resolved == expected and why in reason
    assert precision.describe_precision("fp32", "cpu") == ("fp32", "--precision fp32 asked for")


def test_cpu_flags_are_read_from_the_flags_line(tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nmodel name\t: AMD EPYC\nflags\t\t: fpu sse2 avx2 avx512_bf16\n")
    assert precision.cpu_flags(str(info)) == {"fpu", "sse2", "avx2", "avx512_bf16"}
    assert precision.cpu_flags(str(tmp_path / "absent")) is None


def test_the_runs_first_stderr_line_names_the_precision_and_why(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(precision, "cpu_flags", lambda path="/proc/cpuinfo": {"avx2"})
    cli(["run", "--methods", "no-such-method", "--out", str(tmp_path / "out"), "--quick", "--no-pictures"])
    first = capsys.readouterr().err.splitlines()[0]
    assert first.startswith("precision auto -> fp32 for the learned methods on cpu: the CPU has no bf16 unit")
