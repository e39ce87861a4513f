"""How a run computes on this machine: the encoder's precision and the torch thread count.

Two choices that depend on the machine, not on the experiment, made once at the start of a
command and said in one line each:

- :func:`resolve_precision` turns ``algo.precision`` into ``"fp32"`` or ``"bf16"``. ``auto``
  (the default) takes bf16 only where the hardware runs it natively: a CUDA device that
  supports it, or a CPU with AMX tiles or AVX512-BF16. Elsewhere bf16 autocast is emulated
  and slow: on an AMD EPYC with AVX2 only, a 16-channel 3x3 conv over 2,048 11x11 views ran
  14.5x slower than fp32 and a 1024^3 matmul about 90x slower (``docs/performance.md``), so
  ``auto`` takes fp32 there and an explicit ``bf16`` is kept but warned about.
- :func:`choose_threads` turns ``num_threads`` into a count. ``null`` (the default) takes
  the cores that no other process is using, measured over a short window of
  ``/proc/stat``, and at least one: on a 2-core machine beside another training job that is
  one thread, since two threads on a busy machine spin and run several times slower.
"""

from __future__ import annotations

import os
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import torch

from ucmar.config import PRECISION_OPTIONS

SLOW_BF16 = ("bf16 autocast on a CPU without AMX or AVX512-BF16 is emulated: measured "
             "15-90x slower than fp32 on an AMD EPYC with AVX2 (docs/performance.md)")
SLOW_BF16_WARNING = f"{SLOW_BF16}; algo.precision=auto picks fp32 here"


@dataclass(frozen=True)
class Choice:
    """A value chosen for this machine and the one-line reason printed with it."""

    value: object
    reason: str

    def line(self, name: str) -> str:
        return f"{name}: {self.value} ({self.reason})"


def _cpu_flags() -> set[str]:
    """The CPU's feature flags as ``/proc/cpuinfo`` lists them (empty where it does not)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def native_bf16(device: str = "cpu") -> tuple[bool, str]:
    """Whether ``device`` runs bf16 natively, and what says so."""
    if torch.device(device).type == "cuda":
        ok = torch.cuda.is_available() and torch.cuda.is_bf16_supported()
        return ok, "CUDA bf16 " + ("supported" if ok else "not supported")
    probes = (("AMX tiles", getattr(torch.cpu, "_is_amx_tile_supported", None), "amx_tile"),
              ("AVX512-BF16", getattr(torch.cpu, "_is_avx512_bf16_supported", None),
               "avx512_bf16"))
    flags = None
    for name, probe, flag in probes:
        if probe is not None:
            found = bool(probe())
        else:  # a torch without the probe: read the flag the kernel reports
            flags = _cpu_flags() if flags is None else flags
            found = flag in flags
        if found:
            return True, f"the CPU has {name}"
    capability = torch.backends.cpu.get_cpu_capability()
    return False, f"the CPU has no AMX or AVX512-BF16 (torch capability {capability})"


def resolve_precision(requested: str, device: str = "cpu", resumed: str | None = None) -> Choice:
    """``"fp32"`` or ``"bf16"`` for ``algo.precision=requested`` on ``device``.

    ``auto``: bf16 where :func:`native_bf16`, else fp32; but a resumed run (``resumed``: the
    precision its checkpoint computed with) keeps that one, so that a run cut on one CPU and
    resumed on another goes on computing as it began. An explicit value is kept; a ``bf16``
    on a CPU without native support warns (:data:`SLOW_BF16_WARNING`).
    """
    if requested not in PRECISION_OPTIONS:
        raise ValueError(f"precision={requested!r} is not valid; expected one of "
                         f"{PRECISION_OPTIONS}")
    native, why = native_bf16(device)
    if requested == "auto":
        if resumed is None:
            return Choice("bf16" if native else "fp32", f"auto: {why}")
        if resumed == "bf16" and not native:
            warnings.warn(f"algo.precision=auto resumes a run that computed in bf16, but {why}; "
                          f"{SLOW_BF16}; algo.precision=fp32 resumes it in fp32",
                          RuntimeWarning, stacklevel=2)
        return Choice(resumed, f"auto, as the resumed checkpoint computed; {why}")
    if requested == "bf16" and not native:
        warnings.warn(f"algo.precision=bf16: {why}; {SLOW_BF16_WARNING}", RuntimeWarning,
                      stacklevel=2)
    return Choice(requested, f"set; {why}")


def _cpu_times() -> tuple[int, int] | None:
    """``(busy, total)`` jiffies of all CPUs from ``/proc/stat``; None where it is missing."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()[1:]
    except (OSError, IndexError):
        return None
    values = [int(v) for v in fields[:8]]
    idle = values[3] + values[4]  # idle + iowait
    return sum(values) - idle, sum(values)


def busy_cores(window_s: float = 0.25) -> float | None:
    """How many cores other processes keep busy, averaged over ``window_s`` seconds (this
    process sleeps meanwhile); None where ``/proc/stat`` cannot be read."""
    first = _cpu_times()
    if first is None:
        return None
    time.sleep(window_s)
    second = _cpu_times()
    if second is None or second[1] <= first[1]:
        return None
    share = (second[0] - first[0]) / (second[1] - first[1])
    return share * (os.cpu_count() or 1)


def available_cores() -> int:
    """The cores this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def choose_threads(requested: int | None, *, busy: float | None = None) -> Choice:
    """The torch intra-op thread count for ``num_threads=requested``.

    ``None``: the cores left free by other processes (``available_cores() - busy``, rounded,
    at least 1), where ``busy`` defaults to :func:`busy_cores` measured now. An integer is
    kept as it is.
    """
    if requested is not None:
        return Choice(int(requested), "set")
    cores = available_cores()
    busy = busy_cores() if busy is None else busy
    if busy is None:
        return Choice(1, f"unset; {cores} cores, their load unknown")
    free = max(1, min(cores, round(cores - busy)))
    return Choice(free, f"unset; {busy:.1f} of {cores} cores busy with other processes")


def apply_threads(requested: int | None, *, say=print) -> int:
    """:func:`choose_threads`, set in torch, and said in one line; returns the count."""
    choice = choose_threads(requested)
    torch.set_num_threads(choice.value)
    if say is not None:
        say(choice.line("threads"))
    return choice.value
