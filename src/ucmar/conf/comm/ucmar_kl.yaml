# ucmar with I2C's teacher and an execution operating point (beyond the paper): the
# student gate's target is KL(pi_full || pi_obs) in its top quarter (comm.teacher.target=kl:
# a message counts when it moves the action distribution at all, not only when it sharpens
# it), and held-out evaluation and the exported policies threshold g_hat at 0.4 instead of
# the 0.5 training uses (comm.tau_exec), a threshold chosen on validation maps (the eval
# split at seed 1) as the best episode success at a gate rate <= 0.6 (docs/results.md,
# learn_comm; the choice: docs/experiment-log.md, 2026-12-14). Otherwise the ucmar preset.
name: ucmar_kl
teacher: {target: kl}
tau_exec: 0.4
