"""Run logging: a CSV of every iteration (always), plus wandb (offline by default) or
TensorBoard, and the ``training`` progress bar with ETA (:mod:`ucmar.progress`); the
numbers of the other phases (demonstrations, cloning) reach the backend through
:meth:`RunLogger.log_phase`."""

from __future__ import annotations

import csv
import os
from pathlib import Path

from ucmar.config import LOGGER_BACKENDS, ConfigError, LoggerConfig
from ucmar.progress import PhaseProgress
from ucmar.run_files import METRICS_CSV, is_finite, write_csv


def check_backend(cfg: LoggerConfig) -> None:
    """Fail before any work when the chosen backend cannot run here."""
    if cfg.backend == "tensorboard":
        try:
            import tensorboard  # noqa: F401
        except ImportError as exc:
            others = ", ".join(b for b in LOGGER_BACKENDS if b != "tensorboard")
            raise ConfigError("logger.backend='tensorboard' needs the tensorboard package "
                              f"(pip install tensorboard); valid choices without it: "
                              f"{others}") from exc


class RunLogger:
    """Writes ``metrics.csv`` in ``run_dir`` and mirrors rows to the chosen backend.

    On resume, rows from ``start_iteration`` on (written after the last checkpoint by the
    run that was killed) are dropped, so the CSV matches an uninterrupted run. The
    ``training`` bar starts at :meth:`begin_training` (after any cloning), so that its ETA
    measures training alone.
    """

    def __init__(self, cfg: LoggerConfig, run_dir: str | Path, config: dict,
                 start_iteration: int = 0, total_frames: int = 0, start_frames: int = 0):
        self.cfg = cfg
        self.path = Path(run_dir) / METRICS_CSV
        self.rows: list[dict] = []
        if start_iteration > 0 and self.path.is_file():
            with open(self.path, newline="") as fh:
                # kept as the text they were written as, so they are rewritten unchanged
                self.rows = [r for r in csv.DictReader(fh)
                             if int(float(r["iteration"])) < start_iteration]
        self._wandb = self._tb = None
        if cfg.backend == "wandb" and cfg.mode != "disabled":
            import wandb

            os.environ.setdefault("WANDB_SILENT", "true")
            self._wandb = wandb.init(project=cfg.project, mode=cfg.mode, dir=str(run_dir),
                                     config=config, resume="allow",
                                     id=Path(run_dir).resolve().name.replace("/", "_")[-64:])
        elif cfg.backend == "tensorboard":
            from torch.utils.tensorboard import SummaryWriter

            self._tb = SummaryWriter(log_dir=str(Path(run_dir) / "tensorboard"))
        self._bar = None
        self._frames = (total_frames, start_frames)
        self._phase_steps: dict[str, int] = {}

    def begin_training(self) -> None:
        """Start the ``training`` bar (frames, with reward, SR and gate rate)."""
        total, initial = self._frames
        self._bar = PhaseProgress("training", total, unit="frames", initial=initial,
                                  enabled=self.cfg.progress)

    def log_phase(self, phase: str, numbers: dict) -> None:
        """Mirror one update of a phase (``demonstrations``, ``cloning``) to the backend,
        under ``phase/<name>`` and the phase's own step counter (``phase/step``)."""
        step = self._phase_steps.get(phase, 0)
        self._phase_steps[phase] = step + 1
        finite = {f"{phase}/{k}": v for k, v in numbers.items() if is_finite(v)}
        if self._wandb is not None:
            if step == 0:  # once per phase: its charts follow its own step
                self._wandb.define_metric(f"{phase}/*", step_metric=f"{phase}/step")
            self._wandb.log({**finite, f"{phase}/step": step})
        if self._tb is not None:
            for k, v in finite.items():
                self._tb.add_scalar(k, v, step)

    def log(self, row: dict) -> None:
        self.rows.append(row)
        self._write_csv()
        step = int(row["frames"])
        if self._wandb is not None:
            self._wandb.log({k: v for k, v in row.items() if is_finite(v)}, step=step)
        if self._tb is not None:
            for k, v in row.items():
                if is_finite(v):
                    self._tb.add_scalar(k, v, step)
        if self._bar is not None:
            self._bar.set(step, reward=f"{row.get('reward', float('nan')):.3f}",
                          SR=f"{row.get('success_rate', float('nan')):.2f}",
                          gate=f"{row.get('gate_rate', float('nan')):.2f}")

    def _write_csv(self) -> None:
        write_csv(self.path, self.rows)  # atomic: a failed write keeps the previous file

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
        if self._wandb is not None:
            self._wandb.finish()
        if self._tb is not None:
            self._tb.close()
