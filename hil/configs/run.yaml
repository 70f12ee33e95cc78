# The runtime config of `hil run` (hil/run_config.py): the shipped defaults, every field.
# Copy it, change what your rig needs, and pass it with `hil run --run-config FILE`.
# SI units (m, s, rad, rad/s); unknown fields, wrong types and keys written twice are
# refused naming the file and the field. Every value goes into the run log's header.
# --rate, --duration, --on-exit, --tracker-latency-ms and --fault-timeout-ms override
# their fields here.

description: rig            # rig, human or a description YAML (relative to this file)

safety:                     # the limiter between the policy and every backend (hil/safety.py)
  soft_margin: 0.03490658503988659  # rad (2 deg): soft limits this far inside the joint limits
  velocity_scale: 1.0       # fraction (0, 1] of each joint's max_speed a command may move
  max_tracking_error: 0.35  # rad: the most a command may lead the measured position
  max_acceleration: null    # rad/s^2, or null: no bound on the change of command velocity
  start_tolerance: 0.08726646259971647  # rad (5 deg): how far outside the soft limits a joint may start
  ramp_speed: 0.3           # rad/s: the start-up and rest ramps (capped by the velocity limit)
  stuck_error: 0.3          # rad: a command leading its joint by more than this ...
  stuck_time_s: 1.0         # s: ... for this long is a stuck joint, a fault (exit 3)

exit:                       # how a run ends, however it ends (hil/backend.py)
  behaviour: rest           # hold | rest (ramp to rest_pose, torque off) | off (torque off)
  rest_pose: null           # (n_joints,) rad in the description's joint order; null: neutral
  ramp_timeout_s: 10.0      # s: the rest ramp gives up after this long, torque off anyway

estimator:                  # the ballistic fit of tracker samples (hil/estimator.py)
  latency_s: 0.02           # s: capture-to-arrival delay of the tracker
  window_s: 0.3             # s: fit samples captured at most this long before the newest
  max_samples: 64           # and at most this many
  min_samples: 4            # fewer give no estimate
  stale_s: 0.15             # s: no sample for this long means no sphere
  gate_m: 0.3               # m: a sample this far from the prediction is a glitch, dropped
  max_speed: 40.0           # m/s: two off-track samples this close (plus gate_m) start a track

loop:                       # the fixed-rate loop (hil/loop.py)
  rate_hz: 50.0             # Hz: the policy's control rate
  duration_s: null          # s of policy run; null: until the planned throws end or Ctrl-C
  max_overruns_in_row: 25   # ticks late in a row before the run stops (exit 3)
  max_non_finite_in_row: 5  # ticks of non-finite policy output in a row before it stops

tracker:                    # the simulated tracker's imperfections (--tracker sim)
  rate_hz: 100.0            # samples per second
  noise_m: 0.003            # m: Gaussian noise per axis
  latency_s: 0.02           # s: capture-to-arrival delay
  dropout: 0.0              # probability that a sample is lost

dynamixel:                  # the dynamixel backend (hil/backends/dynamixel.py); its bus: --config
  fault_timeout_s: 0.05     # s: a bus error persisting this long, retried, stops the run (exit 3)
