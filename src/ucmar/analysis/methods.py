"""The methods the analyses compare: ids (``random@<p>`` for the random gate), labels,
plot styles and the paper's order."""

from __future__ import annotations

from collections.abc import Iterable

STYLES = {  # the paper's colours where it names them (ours blue dashed, always orange, ...)
    "ucmar": dict(color="tab:blue", ls="--", marker="o"),
    "ucmar_kl": dict(color="tab:cyan", ls="--", marker="o"),
    "always": dict(color="tab:orange", ls="-", marker="s"),
    "none": dict(color="tab:green", ls="-", marker="*"),
    "random@0.25": dict(color="#b39ddb", ls="-", marker="v"),
    "random@0.5": dict(color="tab:purple", ls="-", marker="^"),
    "random@0.75": dict(color="#4a148c", ls="-", marker="<"),
    "nearest": dict(color="tab:pink", ls="-", marker="D"),
    "ic3net": dict(color="tab:red", ls="-", marker="P"),
    "tarmac": dict(color="tab:brown", ls="-", marker="X"),
}
METHOD_ORDER = ("ucmar", "ucmar_kl", "always", "random@0.25", "random@0.5", "random@0.75", "nearest",
                "none", "ic3net", "tarmac")

def method_id(strategy: str, gate_p: float | None = None) -> str:
    """``random@<p>`` for the random gate (its rate matters), the strategy name otherwise."""
    if strategy == "random":
        return f"random@{float(0.5 if gate_p is None else gate_p):g}"
    return strategy


def parse_method(text: str) -> str:
    """Accept ``random@0.5``, ``random(0.5)``, ``random`` (= p 0.5) and plain names."""
    text = text.strip()
    if text.startswith("random"):
        rest = text[len("random"):].strip("@()= p")
        return method_id("random", float(rest) if rest else 0.5)
    return text


def method_label(method: str, mappo: bool = False) -> str:
    if method.startswith("random@"):
        return f"random (p={method.split('@', 1)[1]})"
    if method == "none":
        return "none (MAPPO)" if mappo else "none (no comm)"
    if method == "ucmar":
        return "ucmar (ours)"
    return method


def style(method: str) -> dict:
    return dict(STYLES.get(method, dict(color="gray", ls=":", marker=".")))


def order_methods(methods: Iterable[str]) -> list[str]:
    methods = list(dict.fromkeys(methods))
    rank = {m: i for i, m in enumerate(METHOD_ORDER)}
    return sorted(methods, key=lambda m: (rank.get(m, len(rank)), m))
