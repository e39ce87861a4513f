"""Published POGEMA-benchmark results, for drawing beside a policy's own (dashed).

Source: the per-episode results that the POGEMA benchmark's authors publish
(``CognitiveAISystems/pogema-benchmark`` at commit ``5503c2c2d0d2324a6e149e50468b559263886a7a``,
``raw_data_MAPF/01-random/<method>.json`` and ``raw_data_MAPF/02-mazes/<method>.json``;
QPLEX and IQL from the ``-tuned`` files), averaged by this project over the 128 maps of
each set (one episode per map, seed 0). DCC at 64 agents has 20 (Random) and 30 (Mazes)
episodes there. These are other instances than the project's benchmark files: compare
shapes, not decimals. ``docs/results.md`` prints the same table with SoC.
"""

from __future__ import annotations

SOURCE = ("POGEMA benchmark per-episode results (pogema-benchmark 5503c2c), mean over its "
          "128 maps")
PUBLISHED_SETS = ("random", "mazes")

# {set: {method: {num_agents: (CSR, ISR)}}}
PUBLISHED = {
    "random": {
        "LaCAM": {8: (1.000, 1.000), 32: (1.000, 1.000), 64: (1.000, 1.000)},
        "SCRIMP": {8: (1.000, 1.000), 32: (0.836, 0.992), 64: (0.180, 0.916)},
        "DCC": {8: (1.000, 1.000), 32: (0.766, 0.988), 64: (0.100, 0.815)},
        "MAMBA": {8: (0.602, 0.916), 32: (0.000, 0.436), 64: (0.000, 0.189)},
        "QPLEX": {8: (0.258, 0.671), 32: (0.000, 0.465), 64: (0.000, 0.294)},
        "IQL": {8: (0.109, 0.491), 32: (0.000, 0.390), 64: (0.000, 0.184)},
    },
    "mazes": {
        "LaCAM": {8: (1.000, 1.000), 32: (1.000, 1.000), 64: (0.906, 0.989)},
        "SCRIMP": {8: (0.977, 0.997), 32: (0.359, 0.924), 64: (0.055, 0.683)},
        "DCC": {8: (0.961, 0.990), 32: (0.289, 0.887), 64: (0.033, 0.541)},
        "MAMBA": {8: (0.516, 0.908), 32: (0.000, 0.405), 64: (0.000, 0.150)},
        "QPLEX": {8: (0.492, 0.781), 32: (0.000, 0.471), 64: (0.000, 0.240)},
        "IQL": {8: (0.063, 0.452), 32: (0.000, 0.335), 64: (0.000, 0.131)},
    },
}
