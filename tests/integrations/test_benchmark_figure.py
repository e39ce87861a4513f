"""benchmark.png: CSR and ISR against the number of agents, one line per policy, and the
published rows of a set dashed beside them."""

import pytest

from ucmar.integrations import benchmark_figure
from ucmar.integrations.published import PUBLISHED


def summary(csr, isr):
    return {n: {"CSR": (c, c - 0.1, c + 0.1), "ISR": (i, i - 0.05, i + 0.05), "instances": 4}
            for n, c, i in zip((8, 32, 64), csr, isr)}


@pytest.fixture
def drawn(monkeypatch, tmp_path):
    figures = []
    monkeypatch.setattr(benchmark_figure, "save_figure",
                        lambda fig, path: figures.append(fig) or path)
    return figures


def test_each_policy_is_a_solid_line_through_its_means(drawn, tmp_path):
    s = {"ucmar": summary((1.0, 0.8, 0.3), (1.0, 0.97, 0.8)),
         "astar": summary((0.9, 0.1, 0.0), (0.98, 0.7, 0.5))}
    benchmark_figure.plot_benchmark(s, tmp_path / "b.png")
    (fig,) = drawn
    csr_ax, isr_ax = fig.axes
    lines = {ln.get_label(): ln for ln in csr_ax.get_lines()}
    assert set(lines) == {"ucmar", "astar"}
    assert list(lines["ucmar"].get_xdata()) == [8, 32, 64]
    assert list(lines["ucmar"].get_ydata()) == [1.0, 0.8, 0.3]
    assert list({ln.get_label(): ln for ln in isr_ax.get_lines()}["astar"].get_ydata()) == \
        [0.98, 0.7, 0.5]
    assert all(ln.get_linestyle() == "-" for ln in csr_ax.get_lines())


def test_the_published_rows_of_a_set_are_dashed(drawn, tmp_path):
    benchmark_figure.plot_benchmark({"ucmar": summary((1.0, 0.8, 0.3), (1, 1, 1))},
                                    tmp_path / "b.png", published="mazes")
    csr_ax, isr_ax = drawn[0].axes
    dashed = {ln.get_label(): ln for ln in csr_ax.get_lines() if ln.get_linestyle() == "--"}
    assert set(dashed) == {f"{m} (published)" for m in PUBLISHED["mazes"]}
    # LaCAM on Mazes: CSR 1.0, 1.0, 0.906 at 8, 32, 64 agents; ISR 0.989 at 64
    assert list(dashed["LaCAM (published)"].get_ydata()) == [1.0, 1.0, 0.906]
    isr = {ln.get_label(): ln for ln in isr_ax.get_lines()}
    assert list(isr["LaCAM (published)"].get_ydata())[-1] == 0.989


def test_a_bad_published_set_is_refused_by_name():
    with pytest.raises(ValueError, match=r"benchmark_published='warehouse'.*'random', 'mazes'"):
        benchmark_figure.check_published("warehouse")


def test_the_figure_is_written_as_a_png(tmp_path):
    path = benchmark_figure.plot_benchmark({"ucmar": summary((1.0, 0.5, 0.0), (1, 0.9, 0.6))},
                                           tmp_path / "f" / "benchmark.png", published="random")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
