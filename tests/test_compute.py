"""The machine-dependent choices: the encoder's precision and the thread count."""

from dataclasses import replace

import pytest

from ucmar import compute
from ucmar.config import ConfigError, ExperimentConfig, validate


@pytest.mark.parametrize("native,expected", [(True, "bf16"), (False, "fp32")])
def test_auto_takes_bf16_only_where_it_is_native(monkeypatch, native, expected):
    monkeypatch.setattr(compute, "native_bf16", lambda device="cpu": (native, "probe"))
    choice = compute.resolve_precision("auto")
    assert choice.value == expected
    assert choice.line("precision") == f"precision: {expected} (auto: probe)"


def test_explicit_bf16_without_native_support_warns_with_the_slowdown(monkeypatch):
    monkeypatch.setattr(compute, "native_bf16", lambda device="cpu": (False, "no AMX"))
    with pytest.warns(RuntimeWarning, match="15-90x slower than fp32"):
        assert compute.resolve_precision("bf16").value == "bf16"
    assert compute.resolve_precision("fp32").value == "fp32"  # no warning needed


def test_explicit_bf16_with_native_support_does_not_warn(monkeypatch, recwarn):
    monkeypatch.setattr(compute, "native_bf16", lambda device="cpu": (True, "AMX"))
    assert compute.resolve_precision("bf16").value == "bf16"
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]


@pytest.mark.parametrize("native", [True, False])
def test_auto_keeps_the_precision_a_resumed_checkpoint_computed_with(monkeypatch, native):
    monkeypatch.setattr(compute, "native_bf16", lambda device="cpu": (native, "probe"))
    choice = compute.resolve_precision("auto", resumed="fp32")
    assert choice.value == "fp32" and "resumed" in choice.reason
    if native:
        assert compute.resolve_precision("auto", resumed="bf16").value == "bf16"
    else:  # kept, but it is the emulated, slow bf16: said so
        with pytest.warns(RuntimeWarning, match="15-90x slower than fp32.*precision=fp32 resumes"):
            assert compute.resolve_precision("auto", resumed="bf16").value == "bf16"
    # an explicit value is the one asked for, whatever the checkpoint computed with
    assert compute.resolve_precision("fp32", resumed="bf16").value == "fp32"


def test_native_bf16_reads_the_cpu_probes(monkeypatch):
    monkeypatch.setattr(compute.torch.cpu, "_is_amx_tile_supported", lambda: False, raising=False)
    monkeypatch.setattr(compute.torch.cpu, "_is_avx512_bf16_supported", lambda: True,
                        raising=False)
    assert compute.native_bf16() == (True, "the CPU has AVX512-BF16")
    monkeypatch.setattr(compute.torch.cpu, "_is_avx512_bf16_supported", lambda: False,
                        raising=False)
    native, why = compute.native_bf16()
    assert not native and "no AMX or AVX512-BF16" in why


def test_a_bad_precision_is_refused_by_name_with_the_choices():
    cfg = ExperimentConfig()
    with pytest.raises(ConfigError, match=r"algo.precision='fp16'.*auto.*fp32.*bf16"):
        validate(replace(cfg, algo=replace(cfg.algo, precision="fp16")))
    with pytest.raises(ValueError, match="precision='fp16'"):
        compute.resolve_precision("fp16")


@pytest.mark.parametrize("busy,expected", [(0.0, 2), (0.4, 2), (0.6, 1), (1.0, 1), (2.0, 1),
                                           (7.0, 1)])
def test_unset_threads_take_the_cores_other_processes_leave_free(monkeypatch, busy, expected):
    monkeypatch.setattr(compute, "available_cores", lambda: 2)
    assert compute.choose_threads(None, busy=busy).value == expected


def test_set_threads_are_kept_and_unknown_load_takes_one(monkeypatch):
    assert compute.choose_threads(3, busy=2.0).value == 3
    monkeypatch.setattr(compute, "busy_cores", lambda window_s=0.25: None)
    monkeypatch.setattr(compute, "available_cores", lambda: 8)
    assert compute.choose_threads(None).value == 1


def test_busy_cores_is_a_share_of_the_machine(monkeypatch):
    samples = iter([(100, 1000), (150, 1100)])  # 50 of 100 jiffies busy: half the machine
    monkeypatch.setattr(compute, "_cpu_times", lambda: next(samples))
    monkeypatch.setattr(compute.os, "cpu_count", lambda: 4)
    assert compute.busy_cores(window_s=0.0) == pytest.approx(2.0)
