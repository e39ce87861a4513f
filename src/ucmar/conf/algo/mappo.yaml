# MAPPO (shared parameters) with the ucmar loss terms of Eq. 36.
total_frames: 100000
num_envs: 16
rollout_steps: 64
epochs: 4
minibatches: 4
lr: 0.0003
gamma: 0.99
gae_lambda: 0.95
clip_epsilon: 0.2
max_grad_norm: 0.5
normalize_advantage: true
beta_v: 0.5
beta_g: 1.0
beta_c: 0.0
beta_e: 0.01
comm_penalty: 0.0
kappa: 0.05  # quantile Huber threshold (return units); 1.0 = the paper's, biased V_wc
