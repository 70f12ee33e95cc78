# PPO settings for `hil train --description human` (meanings: sim/train.py, TrainConfig).
steps: 10000000      # the shipped policy's (hil/policies/MODEL_CARD.md)
n_envs: 256
nthread: 2
torch_threads: 1      # 2 gained 6-18% quiet and lost 5.7x beside another job (docs/training.md)
rollout_torch_threads: 1
n_steps: 16
batch_size: 2048
n_epochs: 5
learning_rate: 3.0e-4
gamma: 0.99
gae_lambda: 0.95
clip_range: 0.2
ent_coef: 0.01
vf_coef: 0.5
max_grad_norm: 0.5
net_arch: [128, 128]
log_std_init: -2.0    # as the rig's: a narrow start keeps what the demonstrations taught
norm_reward: true
checkpoint_every: 500000
demo_throws: 600      # held-pose demonstrations, as the rig's
# The rig as it really is, drawn per episode (sim/perturbation.py; why these ranges:
# docs/training.md, "The rig as it really is").
randomization:
  latency_ms: [0, 80]
  tracker_hz: [30, 120]
  tracker_noise_mm: [0, 20]
  dropout: [0, 0.1]
  damping_scale: [0.7, 2.0]
  kp_scale: [0.7, 1.3]
  mass_scale: [0.8, 1.2]
  armature_scale: [0.8, 1.2]
  action_delay_ticks: [0, 2]
  jitter_ms: [0, 5]
