"""nox sessions: tests, lint, demo (the main job), bench (the performance benchmarks)."""

import nox

nox.options.sessions = ["lint", "tests"]
PYTHON = "3.11"


@nox.session(python=PYTHON)
def tests(session):
    session.install("-e", ".[test]")
    session.run("python", "-m", "pytest", "-q", *session.posargs)


@nox.session(python=PYTHON)
def lint(session):
    session.install("ruff>=0.6")
    session.run("ruff", "check", "src", "tests", "benchmarks", "examples", "noxfile.py")


@nox.session(python=PYTHON)
def demo(session):
    """The README's main job: train ucmar briefly, evaluate, write results and figures."""
    session.install("-e", ".")
    session.run("python", "-m", "ucmar.run", *session.posargs)


BENCHMARKS = ("env_throughput.py", "actor_forward.py", "attention_paths.py",
              "value_estimator.py", "inactive_agents.py", "bptt_update_time.py",
              "train_throughput.py", "threads_precision.py", "run_outputs.py",
              "inference_time.py", "demonstration_memory.py", "device_check.py")


@nox.session(python=PYTHON)
def bench(session):
    """Every performance script of benchmarks/ at its default size, each printing its table
    (device_check.py says "not run" without a CUDA device). ``nox -s bench -- NAME.py ...``
    runs only those; tests/test_benchmarks.py runs each at its smallest settings."""
    session.install("-e", ".")
    for script in session.posargs or BENCHMARKS:
        session.run("python", f"benchmarks/{script}")
