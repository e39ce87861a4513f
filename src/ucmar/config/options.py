"""The valid choices of every option with a fixed set of values, written once.

:data:`CHOICES` maps each such option to its values (:func:`ucmar.config.validate` checks
them); the modules, the env and the analyses import their tuples from here. Plain data:
this file imports nothing.
"""

from __future__ import annotations

# the map families of env.family; ucmar.envs.maps.MAP_FAMILIES maps each to its generator
# (tests/envs/test_maps.py holds the two to the same names, in this order)
MAP_FAMILY_NAMES = ("random", "mazes", "warehouse", "file", "benchmark_random",
                    "benchmark_mazes")
ON_TARGET = ("finish", "nothing")
COLLISION_SYSTEMS = ("priority", "block_both", "soft")
MESSENGERS = ("none", "attention", "tarmac", "ic3net")
GATES = ("constant", "random", "student", "ic3net")
GATE_MODES = ("straight_through", "soft", "sampled")
MESSAGE_INITS = ("orthogonal", "default")
DISTANCES = ("chebyshev", "manhattan", "euclidean")
TEACHER_TARGETS = ("binary", "soft", "action_flip", "magnitude", "kl", "advantage")
# what the student gate learns from under imitation (ucmar.losses.imitation_gate)
IMITATION_GATE_SCORES = ("gain", "kl", "dh", "conflict", "near")
RECURRENT_CELLS = ("gru", "lstm")
ENCODERS = ("cnn", "mlp")
PRECISIONS = ("fp32", "bf16")  # what the encoder runs in
PRECISION_OPTIONS = ("auto", *PRECISIONS)  # algo.precision: auto chooses for the machine
SCHEDULES = ("constant", "linear")  # ucmar.training.schedules
# the planners behaviour cloning imitates (ucmar.envs.experts)
EXPERTS = ("prioritised", "lacam", "pibt")
# what rewrites the actor's actions at execution (ucmar.envs.collision_shield): nothing,
# one step of PIBT over the policy's own preferences (CS-PIBT) over the whole instance
# (centralised), or each agent's step of it over the agents in its view (local); "_swap":
# with PIBT's swap operation, read from the views' guidance channels (ucmar.envs.shield_swap)
SHIELDS = ("none", "pibt", "pibt_local", "pibt_swap", "pibt_local_swap")
LOCAL_SHIELDS = ("pibt_local", "pibt_local_swap")  # each agent's step over its own view
SWAP_SHIELDS = ("pibt_swap", "pibt_local_swap")  # those with the swap operation
# guided_priority's thresholds (ucmar.envs.guidance.priority_bits): one channel per
# "steps off the goal >= k" and per "start-to-goal distance >= d", the two parts of PIBT's
# and LaCAM's agent priority (ucmar.envs.lacam)
PRIORITY_OFF_GOAL_STEPS = (1, 2, 4, 8, 16, 32, 64)
PRIORITY_START_DISTANCES = tuple(range(4, 49, 4))
# observation name -> channels C of its (C, S, S) view: the paper's 3 (obstacles, agents,
# goal), those plus 4 guidance channels (one per move), those plus where the agents stood
# one step before, or the guided 7 plus the agent's own priority bits (ucmar.envs.pogema)
OBSERVATION_CHANNELS = {
    "pogema": 3, "guided": 7, "guided_history": 8,
    "guided_priority": 7 + len(PRIORITY_OFF_GOAL_STEPS) + len(PRIORITY_START_DISTANCES),
}
OBSERVATIONS = tuple(OBSERVATION_CHANNELS)
LOGGER_BACKENDS = ("csv", "wandb", "tensorboard", "none")
LOGGER_MODES = ("offline", "online", "disabled")

# option path -> its valid values (env.family is checked on its own, against
# MAP_FAMILY_NAMES, before these)
CHOICES = {
    "env.on_target": ON_TARGET,
    "env.collision_system": COLLISION_SYSTEMS,
    "env.observation": OBSERVATIONS,
    "comm.messenger": MESSENGERS,
    "comm.gate": GATES,
    "comm.gate_mode": GATE_MODES,
    "comm.message_init": MESSAGE_INITS,
    "comm.selector.distance": DISTANCES,
    "comm.teacher.target": TEACHER_TARGETS,
    "comm.core": (None, *RECURRENT_CELLS),
    "model.recurrent": (None, *RECURRENT_CELLS),
    "model.encoder": ENCODERS,
    "algo.precision": PRECISION_OPTIONS,
    "algo.imitation.gate_score": (None, *IMITATION_GATE_SCORES),
    "algo.lr_schedule": SCHEDULES,
    "algo.imitation.lr_schedule": SCHEDULES,
    "algo.entropy_schedule": SCHEDULES,
    "algo.compile": (False, True),
    "logger.backend": LOGGER_BACKENDS,
    "logger.mode": LOGGER_MODES,
    "algo.imitation.expert": EXPERTS,
    "eval.shield": SHIELDS,
}
