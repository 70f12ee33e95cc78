# PPO settings for `hil train --description human` (meanings: sim/train.py, TrainConfig).
steps: 2000000       # after the planner's DAgger rounds, as the rig's (docs/training.md)
n_envs: 256
nthread: 2
torch_threads: 1      # 2 gained 6-18% quiet and lost 5.7x beside another job (docs/training.md)
rollout_torch_threads: 1
n_steps: 16
batch_size: 2048
n_epochs: 5
learning_rate: 1.0e-4  # slow: PPO refines what the planner taught
gamma: 0.99
gae_lambda: 0.95
clip_range: 0.2
ent_coef: 0.0
vf_coef: 0.5
max_grad_norm: 0.5
net_arch: [256, 256]  # wider: it fits the planner's labels better (docs/training.md)
log_std_init: -1.0
norm_reward: true
checkpoint_every: 500000
demo_throws: 600      # per round
demo_epochs: 40
demo_teacher: planner # the model-based planner, tick by tick (sim/planner.py)
demo_rounds: 6        # DAgger: after the first, the student drives and the planner labels
action_levels: true   # a level per action (sim/action_levels.py): the planner's choices jump
guide_minibatches: 10 # cloning steps per PPO update keep PPO near the teacher...
guide_fraction: 1.0   # ...for the whole run
critic_warmup_steps: 300000  # the critic learns first, the cloned actor held
level_temperature: 0.33      # sampled levels stay near the clone's choices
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
