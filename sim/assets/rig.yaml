# The servo rig: a ~1 m torso/neck/leg humanoid on 12 Dynamixel X-series servos.
# Rig frame: origin on the ground midway between the feet, x forward, y left, z up.
# Every position below is in the rig frame at the neutral pose (all joint angles zero):
# a body's `anchor` is where its joint (or weld) sits, a geom's `center` is its centre.
# Where the numbers come from: sim/assets/README.md.
name: rig
control_period_s: 0.02      # policy step (50 Hz)
physics_timestep_s: 0.01    # 2 physics steps per control step
# The servos' Profile Velocity, as a fraction of each joint's max_speed_rad_s: a joint lags
# its setpoint and then catches up faster than it, so at 1.0 dodges had 11% of their ticks
# over the limit; at 0.85 0.1%, and balance still holds for a damped servo, which at 0.75-0.8
# it did not (sim/assets/README.md).
profile_speed_fraction: 0.85
# The speed the waist and neck come back to neutral at once the body holds neutral, as a
# fraction of max_speed_rad_s (the crouch comes up at its profile speed): all joints coming
# back at the profile's 0.85 swung the waist yaw to 1.4 of its limit as the waist unbent;
# at 0.6 1.13, and every dodge is back within 1 s (sim/assets/README.md).
return_speed_fraction: 0.6
crouch_pose_deg:            # joint angles at full crouch (action crouch = 1)
  left_ankle_pitch: 50
  left_knee: 100
  left_hip_pitch: 50
  right_ankle_pitch: 50
  right_knee: 100
  right_hip_pitch: 50
feet: [left_foot, right_foot]
torso: abdomen              # the body the waist joints move ("torso" of the paper)
waist_parent: pelvis        # the paper's "waist" the torso angle is measured against
head: head                  # the body the neck joints move
legs:                       # upper-leg bodies whose inclination is the paper's crouch angle
  - left_thigh
  - right_thigh

bodies:
  # The left leg is the root of the tree (its foot is welded to the ground); the right leg
  # hangs from the pelvis and receives the same joint angles, so its foot stays on its pad.
  - {name: left_foot,  parent: world, anchor: [0, 0.06, 0], mass_kg: 0.25, vulnerability: 5,
     geom: {type: box, center: [0.02, 0.06, 0.015], half_size: [0.08, 0.045, 0.015]}}
  - {name: left_shin,  parent: left_foot, anchor: [0, 0.06, 0.05], mass_kg: 0.35, vulnerability: 5,
     geom: {type: capsule, center: [0, 0.06, 0.15], radius: 0.03, half_length: 0.07}}
  - {name: left_thigh, parent: left_shin, anchor: [0, 0.06, 0.25], mass_kg: 0.40, vulnerability: 4,
     geom: {type: capsule, center: [0, 0.06, 0.35], radius: 0.035, half_length: 0.065}}
  - {name: pelvis,     parent: left_thigh, anchor: [0, 0.06, 0.45], mass_kg: 0.60, vulnerability: 3,
     geom: {type: box, center: [0, 0, 0.48], half_size: [0.055, 0.10, 0.04]}}
  - {name: right_thigh, parent: pelvis, anchor: [0, -0.06, 0.45], mass_kg: 0.40, vulnerability: 4,
     geom: {type: capsule, center: [0, -0.06, 0.35], radius: 0.035, half_length: 0.065}}
  - {name: right_shin, parent: right_thigh, anchor: [0, -0.06, 0.25], mass_kg: 0.35, vulnerability: 5,
     geom: {type: capsule, center: [0, -0.06, 0.15], radius: 0.03, half_length: 0.07}}
  - {name: right_foot, parent: right_shin, anchor: [0, -0.06, 0.05], mass_kg: 0.25, vulnerability: 5,
     geom: {type: box, center: [0.02, -0.06, 0.015], half_size: [0.08, 0.045, 0.015]}}
  - {name: abdomen,    parent: pelvis, anchor: [0, 0, 0.53], mass_kg: 0.50, vulnerability: 3,
     geom: {type: box, center: [0, 0, 0.575], half_size: [0.05, 0.085, 0.045]}}
  - {name: chest,      parent: abdomen, anchor: [0, 0, 0.62], mass_kg: 0.80, vulnerability: 2,
     geom: {type: box, center: [0, 0, 0.71], half_size: [0.06, 0.11, 0.09]}}
  - {name: left_shoulder,  parent: chest, anchor: [0, 0.15, 0.77], mass_kg: 0.12, vulnerability: 3,
     geom: {type: capsule, center: [0, 0.15, 0.70], radius: 0.03, half_length: 0.045}}
  - {name: left_forearm,   parent: chest, anchor: [0, 0.15, 0.62], mass_kg: 0.10, vulnerability: 4,
     geom: {type: capsule, center: [0, 0.15, 0.55], radius: 0.028, half_length: 0.045}}
  - {name: right_shoulder, parent: chest, anchor: [0, -0.15, 0.77], mass_kg: 0.12, vulnerability: 3,
     geom: {type: capsule, center: [0, -0.15, 0.70], radius: 0.03, half_length: 0.045}}
  - {name: right_forearm,  parent: chest, anchor: [0, -0.15, 0.62], mass_kg: 0.10, vulnerability: 4,
     geom: {type: capsule, center: [0, -0.15, 0.55], radius: 0.028, half_length: 0.045}}
  - {name: head,       parent: chest, anchor: [0, 0, 0.80], mass_kg: 0.35, vulnerability: 1,
     geom: {type: sphere, center: [0, 0, 0.89], radius: 0.07}}
  - {name: neck,       parent: head, anchor: [0, 0, 0.80], mass_kg: 0.05, vulnerability: 2,
     geom: {type: capsule, center: [0, 0, 0.81], radius: 0.025, half_length: 0.01}}

# Joints in canonical order (the order of every joint vector in the project).
# Angles: positive knee/hip/ankle = flexion that crouches; positive waist/neck pitch bends
# forward, positive roll leans to the rig's right, positive yaw turns to its left.
# The right leg's chain runs pelvis -> foot, so its axes are the left's negated.
# servo: the Dynamixel model driving the joint (firmware_configs/); speeds and torques are
# ~90% of its no-load speed (no_load_speed_rad_s) and ~75% of its stall torque at 12 V
# (ROBOTIS e-manual).
# kp (N.m/rad), kv (N.m.s/rad), armature (kg.m^2, the gearbox's reflected rotor inertia)
# make the twin's position servo; max_acceleration_rad_s2 is the servos' Profile
# Acceleration (100 x 214.577 rev/min^2 in firmware_configs/rig_servos.yaml), which the
# setpoints follow.
joints:
  - {name: left_ankle_pitch,  body: left_shin,  axis: [0, 1, 0],  range_deg: [-20, 55], max_speed_rad_s: 2.8, max_torque_nm: 8.0, servo: XM540-W270, no_load_speed_rad_s: 3.14, kp: 160, kv: 10.0, armature: 0.02, max_acceleration_rad_s2: 37.45}
  - {name: left_knee,         body: left_thigh, axis: [0, -1, 0], range_deg: [-5, 120], max_speed_rad_s: 2.8, max_torque_nm: 8.0, servo: XM540-W270, no_load_speed_rad_s: 3.14, kp: 160, kv: 10.0, armature: 0.02, max_acceleration_rad_s2: 37.45}
  - {name: left_hip_pitch,    body: pelvis,     axis: [0, 1, 0],  range_deg: [-20, 80], max_speed_rad_s: 2.8, max_torque_nm: 8.0, servo: XM540-W270, no_load_speed_rad_s: 3.14, kp: 160, kv: 10.0, armature: 0.02, max_acceleration_rad_s2: 37.45}
  - {name: right_hip_pitch,   body: right_thigh, axis: [0, -1, 0], range_deg: [-20, 80], max_speed_rad_s: 2.8, max_torque_nm: 8.0, servo: XM540-W270, no_load_speed_rad_s: 3.14, kp: 160, kv: 10.0, armature: 0.02, max_acceleration_rad_s2: 37.45}
  - {name: right_knee,        body: right_shin, axis: [0, 1, 0],  range_deg: [-5, 120], max_speed_rad_s: 2.8, max_torque_nm: 8.0, servo: XM540-W270, no_load_speed_rad_s: 3.14, kp: 160, kv: 10.0, armature: 0.02, max_acceleration_rad_s2: 37.45}
  - {name: right_ankle_pitch, body: right_foot, axis: [0, -1, 0], range_deg: [-20, 55], max_speed_rad_s: 2.8, max_torque_nm: 8.0, servo: XM540-W270, no_load_speed_rad_s: 3.14, kp: 160, kv: 10.0, armature: 0.02, max_acceleration_rad_s2: 37.45}
  - {name: waist_yaw,   body: abdomen, axis: [0, 0, 1],  range_deg: [-90, 90], max_speed_rad_s: 4.3, max_torque_nm: 3.0, servo: XM430-W350, no_load_speed_rad_s: 4.82, kp: 60, kv: 3.0, armature: 0.012, max_acceleration_rad_s2: 37.45}
  - {name: waist_pitch, body: abdomen, axis: [0, 1, 0],  range_deg: [-30, 60], max_speed_rad_s: 2.8, max_torque_nm: 8.0, servo: XM540-W270, no_load_speed_rad_s: 3.14, kp: 160, kv: 8.0, armature: 0.02, max_acceleration_rad_s2: 37.45}
  - {name: waist_roll,  body: abdomen, axis: [1, 0, 0], range_deg: [-40, 40], max_speed_rad_s: 2.8, max_torque_nm: 8.0, servo: XM540-W270, no_load_speed_rad_s: 3.14, kp: 160, kv: 8.0, armature: 0.02, max_acceleration_rad_s2: 37.45}
  - {name: neck_yaw,    body: head,    axis: [0, 0, 1],  range_deg: [-80, 80], max_speed_rad_s: 5.4, max_torque_nm: 1.1, servo: XL430-W250, no_load_speed_rad_s: 5.97, kp: 20, kv: 1.0, armature: 0.008, max_acceleration_rad_s2: 37.45}
  - {name: neck_pitch,  body: head,    axis: [0, 1, 0],  range_deg: [-30, 40], max_speed_rad_s: 5.4, max_torque_nm: 1.1, servo: XL430-W250, no_load_speed_rad_s: 5.97, kp: 20, kv: 1.0, armature: 0.008, max_acceleration_rad_s2: 37.45}
  - {name: neck_roll,   body: head,    axis: [1, 0, 0], range_deg: [-30, 30], max_speed_rad_s: 5.4, max_torque_nm: 1.1, servo: XL430-W250, no_load_speed_rad_s: 5.97, kp: 20, kv: 1.0, armature: 0.008, max_acceleration_rad_s2: 37.45}
