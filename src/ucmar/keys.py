"""Every tensordict key that ucmar's parts exchange: the one place where they are named.

All per-agent entries live under the agent group :data:`GROUP` (``"agents"``), following
TorchRL's multi-agent convention: the agent dimension is the last batch dimension of the
``"agents"`` sub-tensordict, so a per-agent feature of size ``F`` has shape ``(*B, N, F)``.
Modules take their keys as constructor arguments and use these as defaults.

Shapes below use ``*B`` for any leading batch dims (environments, time), ``N`` agents,
``S = 2R+1`` the observation side, ``k`` neighbour slots, ``d`` feature sizes, ``K`` quantiles.
"""

from __future__ import annotations

GROUP = "agents"


def agents(name: str) -> tuple[str, str]:
    """The nested key ``("agents", name)``."""
    return (GROUP, name)


# --- written by the environment (ucmar.envs) ----------------------------------------------
# float32 (*B, N, C, S, S): obstacles, agents, goal; C = 3, or 7 with the 4 guidance channels
OBSERVATION = agents("observation")
POSITION = agents("position")  # int64 (*B, N, 2): (row, col) in map coordinates
GOAL = agents("goal")  # int64 (*B, N, 2)
ACTIVE = agents("active")  # bool (*B, N): the agent is on the map and acts this step
ACTION = agents("action")  # int64 (*B, N): 0 wait, 1 up, 2 down, 3 left, 4 right
REWARD = agents("reward")  # float32 (*B, N, 1)
DONE = agents("done")  # bool (*B, N, 1)
TERMINATED = agents("terminated")  # bool (*B, N, 1)
TRUNCATED = agents("truncated")  # bool (*B, N, 1)
TEAM_DONE = "done"  # bool (*B, 1)
TEAM_TERMINATED = "terminated"
TEAM_TRUNCATED = "truncated"
STEP_COUNT = "step_count"  # int64 (*B, 1): steps taken in the current episode
# running per-episode statistics, read by ucmar.metrics at the end of an episode
ARRIVED = agents("arrived")  # bool (*B, N): reached its goal at least once this episode
ARRIVAL_STEP = agents("arrival_step")  # int64 (*B, N): step of first arrival, 0 if none yet
COLLISIONS = agents("collisions")  # int64 (*B, N): agent-agent blocked moves so far
OBSTACLE_BUMPS = agents("obstacle_bumps")  # int64 (*B, N): moves into walls so far

# --- written by the actor (ucmar.modules) -------------------------------------------------
Z_OBS = agents("z_obs")  # (*B, N, d) the encoding z_obs = Enc(o) (Sec. 5.1)
HIDDEN = agents("hidden")  # (*B, N, d) recurrent state (optional core)
CELL = agents("cell")  # (*B, N, d) LSTM cell state (optional core, LSTM only)
IS_INIT = "is_init"  # bool (*B, 1): first step of an episode (TorchRL InitTracker); resets the core
NEIGHBOURS = agents("neighbours")  # int64 (*B, N, k) neighbour indices (Eq. 14)
NEIGHBOUR_MASK = agents("neighbour_mask")  # bool (*B, N, k): True where a slot is a neighbour
MESSAGE = agents("message")  # (*B, N, d) aggregated incoming message Msg_i (Eq. 18)
GATE_PROB = agents("gate_prob")  # (*B, N, 1) soft gate g_hat (Eq. 19) or the gate's probability
GATE = agents("gate")  # (*B, N, 1) hard gate g in {0, 1} (Eq. 21): what is counted and penalised
GATE_WEIGHT = agents("gate_weight")  # (*B, N, 1) what multiplies Msg: g_hat in training, g at execution
# (*B, N, 1) the student gate's exploratory opening in {0, 1} (comm.gate_explore; training only)
GATE_EXPLORE = agents("gate_explore")
GATE_LOG_PROB = agents("gate_log_prob")  # (*B, N) log-prob of a sampled gate action (IC3Net)
Z_FUSE = agents("z_fuse")  # (*B, N, d) Fuse(z_obs, gate_weight * Msg) (Eq. 20/22)
LOGITS = agents("logits")  # (*B, N, 5) policy logits (Eq. 23)
SAMPLE_LOG_PROB = agents("sample_log_prob")  # (*B, N) log pi(a)

# --- written by the teacher and the critic (training only) -------------------------------
LOGITS_OBS = agents("logits_obs")  # (*B, N, 5) head(z_obs)  (Eq. 24)
LOGITS_FULL = agents("logits_full")  # (*B, N, 5) head(Fuse(z_obs, Msg))  (Eq. 25-26)
ENTROPY_REDUCTION = agents("entropy_reduction")  # (*B, N, 1) dH (Eq. 27)
GATE_TARGET = agents("gate_target")  # (*B, N, 1) teacher target y (Eq. 29/30), detached
QUANTILES_NC = agents("quantiles_nc")  # (*B, N, K) Q_nc (Eq. 32)
QUANTILES_DELTA = agents("quantiles_delta")  # (*B, N, K) dQ (Eq. 34)
QUANTILES = agents("quantiles")  # (*B, N, K) Q_wc = Q_nc + dQ (Eq. 35)
STATE_VALUE = agents("state_value")  # (*B, N, 1) V_wc = mean_k Q_wc, read by GAE
VALUE_UNCERTAINTY = agents("value_uncertainty")  # (*B, N, 1) range z_K - z_1 (Eq. 7)
ADVANTAGE = agents("advantage")  # (*B, N, 1)
VALUE_TARGET = agents("value_target")  # (*B, N, 1) lambda-return target
# int64 (*B, N): the prioritised planner's action, what behaviour cloning imitates
EXPERT_ACTION = agents("expert_action")
# bool (*B, N): the agent-steps whose expert action enters the cloning loss (label hygiene)
CLONED = agents("cloned")
