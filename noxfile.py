"""nox sessions: tests, lint, demo (the main job), bench (the benchmark scripts)."""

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
    session.run("ruff", "check", "src", "tests", "benchmarks", "noxfile.py")


@nox.session(python=PYTHON)
def demo(session):
    """The README's main job: train ucmar briefly, evaluate, write results and figures."""
    session.install("-e", ".")
    session.run("python", "-m", "ucmar.run", *session.posargs)


@nox.session(python=PYTHON)
def bench(session):
    """Every benchmark script, each printing its table."""
    session.install("-e", ".")
    for script in ("env_throughput.py", "actor_forward.py", "train_throughput.py"):
        session.run("python", f"benchmarks/{script}", *session.posargs)
