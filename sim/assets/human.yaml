# The paper's virtual human: a 1.75 m, 70 kg adult built of boxes, spheres and capsules,
# feet fixed to the ground, arms still; neck, waist, hips, knees (and ankles) move.
# Same frames, conventions and joint set as rig.yaml (the paper's spherical waist and neck
# are three hinges each; its hips move only in flexion, the one the crouch uses).
# Segment lengths and masses: Winter's anthropometric tables (fractions of height and mass);
# joint ranges and speeds: voluntary human ranges of motion and speeds, kept well below
# athletic peaks so that motions stay at human speeds. See sim/assets/README.md.
name: human
control_period_s: 0.02
physics_timestep_s: 0.01
# The joints' setpoints cruise at 0.85 of max_speed_rad_s, and the waist and neck come back
# to neutral at 0.6 of it: with the setpoints at the limit, a joint that lags them catches up
# faster, and dodges had 8-14% of their ticks over a limit, peaking at 1.7 of it
# (sim/assets/README.md).
profile_speed_fraction: 0.85
return_speed_fraction: 0.6
crouch_pose_deg:
  left_ankle_pitch: 30
  left_knee: 60
  left_hip_pitch: 30
  right_ankle_pitch: 30
  right_knee: 60
  right_hip_pitch: 30
feet: [left_foot, right_foot]
torso: abdomen
waist_parent: pelvis
head: head
legs: [left_thigh, right_thigh]

bodies:
  - {name: left_foot,  parent: world, anchor: [0, 0.10, 0], mass_kg: 1.0, vulnerability: 5,
     geom: {type: box, center: [0.05, 0.10, 0.035], half_size: [0.13, 0.05, 0.035]}}
  - {name: left_shin,  parent: left_foot, anchor: [0, 0.10, 0.08], mass_kg: 3.3, vulnerability: 5,
     geom: {type: capsule, center: [0, 0.10, 0.29], radius: 0.055, half_length: 0.155}}
  - {name: left_thigh, parent: left_shin, anchor: [0, 0.10, 0.50], mass_kg: 7.0, vulnerability: 4,
     geom: {type: capsule, center: [0, 0.10, 0.71], radius: 0.075, half_length: 0.135}}
  - {name: pelvis,     parent: left_thigh, anchor: [0, 0.10, 0.92], mass_kg: 10.0, vulnerability: 3,
     geom: {type: box, center: [0, 0, 0.97], half_size: [0.10, 0.17, 0.08]}}
  - {name: right_thigh, parent: pelvis, anchor: [0, -0.10, 0.92], mass_kg: 7.0, vulnerability: 4,
     geom: {type: capsule, center: [0, -0.10, 0.71], radius: 0.075, half_length: 0.135}}
  - {name: right_shin, parent: right_thigh, anchor: [0, -0.10, 0.50], mass_kg: 3.3, vulnerability: 5,
     geom: {type: capsule, center: [0, -0.10, 0.29], radius: 0.055, half_length: 0.155}}
  - {name: right_foot, parent: right_shin, anchor: [0, -0.10, 0.08], mass_kg: 1.0, vulnerability: 5,
     geom: {type: box, center: [0.05, -0.10, 0.035], half_size: [0.13, 0.05, 0.035]}}
  - {name: abdomen,    parent: pelvis, anchor: [0, 0, 1.05], mass_kg: 9.7, vulnerability: 3,
     geom: {type: box, center: [0, 0, 1.13], half_size: [0.09, 0.15, 0.08]}}
  - {name: chest,      parent: abdomen, anchor: [0, 0, 1.21], mass_kg: 15.1, vulnerability: 2,
     geom: {type: box, center: [0, 0, 1.34], half_size: [0.10, 0.17, 0.13]}}
  - {name: left_shoulder,  parent: chest, anchor: [0, 0.24, 1.45], mass_kg: 2.0, vulnerability: 3,
     geom: {type: capsule, center: [0, 0.24, 1.31], radius: 0.045, half_length: 0.10}}
  - {name: left_forearm,   parent: chest, anchor: [0, 0.24, 1.17], mass_kg: 1.5, vulnerability: 4,
     geom: {type: capsule, center: [0, 0.24, 1.01], radius: 0.04, half_length: 0.12}}
  - {name: right_shoulder, parent: chest, anchor: [0, -0.24, 1.45], mass_kg: 2.0, vulnerability: 3,
     geom: {type: capsule, center: [0, -0.24, 1.31], radius: 0.045, half_length: 0.10}}
  - {name: right_forearm,  parent: chest, anchor: [0, -0.24, 1.17], mass_kg: 1.5, vulnerability: 4,
     geom: {type: capsule, center: [0, -0.24, 1.01], radius: 0.04, half_length: 0.12}}
  - {name: head,       parent: chest, anchor: [0, 0, 1.50], mass_kg: 5.0, vulnerability: 1,
     geom: {type: sphere, center: [0, 0, 1.64], radius: 0.11}}
  - {name: neck,       parent: head, anchor: [0, 0, 1.50], mass_kg: 0.7, vulnerability: 2,
     geom: {type: capsule, center: [0, 0, 1.51], radius: 0.05, half_length: 0.02}}

# Speeds: voluntary (not athletic) angular speeds; torques: healthy-adult maxima. The
# armature stands for the muscles' own inertia; it also keeps the stiff position loops
# stable at the 10 ms physics step (the hanging leg's light foot oscillated without it).
joints:
  - {name: left_ankle_pitch,  body: left_shin,  axis: [0, 1, 0],  range_deg: [-20, 35], max_speed_rad_s: 5.0, no_load_speed_rad_s: 6.0, max_torque_nm: 150, kp: 3000, kv: 300, armature: 0.5}
  - {name: left_knee,         body: left_thigh, axis: [0, -1, 0], range_deg: [0, 140],  max_speed_rad_s: 6.0, no_load_speed_rad_s: 7.2, max_torque_nm: 200, kp: 3000, kv: 300, armature: 0.5}
  - {name: left_hip_pitch,    body: pelvis,     axis: [0, 1, 0],  range_deg: [-20, 110], max_speed_rad_s: 6.0, no_load_speed_rad_s: 7.2, max_torque_nm: 200, kp: 3000, kv: 300, armature: 0.5}
  - {name: right_hip_pitch,   body: right_thigh, axis: [0, -1, 0], range_deg: [-20, 110], max_speed_rad_s: 6.0, no_load_speed_rad_s: 7.2, max_torque_nm: 200, kp: 3000, kv: 300, armature: 0.5}
  - {name: right_knee,        body: right_shin, axis: [0, 1, 0],  range_deg: [0, 140],  max_speed_rad_s: 6.0, no_load_speed_rad_s: 7.2, max_torque_nm: 200, kp: 3000, kv: 300, armature: 0.5}
  - {name: right_ankle_pitch, body: right_foot, axis: [0, -1, 0], range_deg: [-20, 35], max_speed_rad_s: 5.0, no_load_speed_rad_s: 6.0, max_torque_nm: 150, kp: 3000, kv: 300, armature: 0.5}
  - {name: waist_yaw,   body: abdomen, axis: [0, 0, 1], range_deg: [-45, 45], max_speed_rad_s: 3.0, no_load_speed_rad_s: 3.6, max_torque_nm: 100, kp: 1500, kv: 100, armature: 0.3}
  - {name: waist_pitch, body: abdomen, axis: [0, 1, 0], range_deg: [-25, 70], max_speed_rad_s: 3.0, no_load_speed_rad_s: 3.6, max_torque_nm: 150, kp: 2000, kv: 120, armature: 0.3}
  - {name: waist_roll,  body: abdomen, axis: [1, 0, 0], range_deg: [-30, 30], max_speed_rad_s: 3.0, no_load_speed_rad_s: 3.6, max_torque_nm: 150, kp: 2000, kv: 120, armature: 0.3}
  - {name: neck_yaw,    body: head,    axis: [0, 0, 1], range_deg: [-70, 70], max_speed_rad_s: 5.0, no_load_speed_rad_s: 6.0, max_torque_nm: 20, kp: 150, kv: 6, armature: 0.05}
  - {name: neck_pitch,  body: head,    axis: [0, 1, 0], range_deg: [-50, 60], max_speed_rad_s: 5.0, no_load_speed_rad_s: 6.0, max_torque_nm: 20, kp: 150, kv: 6, armature: 0.05}
  - {name: neck_roll,   body: head,    axis: [1, 0, 0], range_deg: [-40, 40], max_speed_rad_s: 5.0, no_load_speed_rad_s: 6.0, max_torque_nm: 20, kp: 150, kv: 6, armature: 0.05}
