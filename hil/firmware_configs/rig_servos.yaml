# The rig's 12 servos, one per joint of sim/assets/rig.yaml, in its canonical order.
# Loaded and validated by hil/dynamixel/config.py (`hil config check`).
#
# Units are the registers' own (ROBOTIS e-manual, X-series control table):
#   *_ticks                position, 4096 ticks/rev; 2048 is the joint's zero
#   velocity_limit         EEPROM Velocity Limit (44), 0.229 rpm units; at least the
#                          description's max_speed (117 = 2.81 rad/s, 180 = 4.32, 226 = 5.42)
#   profile_velocity       RAM Profile Velocity (112), 0.229 rpm units (0: unlimited); the
#                          twin's profile speed, the description's profile_speed_fraction
#                          of max_speed (99 = 2.37 rad/s, 152 = 3.65, 191 = 4.58)
#   profile_acceleration   RAM Profile Acceleration (108), 214.577 rev/min^2 units
#                          (100 = 37.5 rad/s^2; 0: unlimited)
#   position_*_gain        RAM Position P/I/D Gain (84/82/80), the firmware's raw gains
#                          (factory: P 800 on XM, 640 on XL430)
#   current_limit          EEPROM Current Limit (38), 2.69 mA units (XM only; factory max)
# direction: 1 or -1; -1 sets the Drive Mode (10) reverse bit. homing_offset_ticks is the
# Homing Offset (20) register: the firmware adds it to the encoder so that 2048 is the
# joint's zero. Both are applied by the servo, so the host sees joint-frame ticks; set them
# per servo when the rig is calibrated (the values below assume servos mounted at zero).
# Position limits are the twin's joint range rounded inwards to whole ticks.
servos:
  - {joint: left_ankle_pitch, id: 1, model: XM540-W270, direction: 1, homing_offset_ticks: 0,
     min_position_ticks: 1821, max_position_ticks: 2673, velocity_limit: 117,
     profile_velocity: 99, profile_acceleration: 100,
     position_p_gain: 800, position_i_gain: 0, position_d_gain: 0, current_limit: 2047}
  - {joint: left_knee, id: 2, model: XM540-W270, direction: 1, homing_offset_ticks: 0,
     min_position_ticks: 1992, max_position_ticks: 3413, velocity_limit: 117,
     profile_velocity: 99, profile_acceleration: 100,
     position_p_gain: 800, position_i_gain: 0, position_d_gain: 0, current_limit: 2047}
  - {joint: left_hip_pitch, id: 3, model: XM540-W270, direction: 1, homing_offset_ticks: 0,
     min_position_ticks: 1821, max_position_ticks: 2958, velocity_limit: 117,
     profile_velocity: 99, profile_acceleration: 100,
     position_p_gain: 800, position_i_gain: 0, position_d_gain: 0, current_limit: 2047}
  - {joint: right_hip_pitch, id: 4, model: XM540-W270, direction: 1, homing_offset_ticks: 0,
     min_position_ticks: 1821, max_position_ticks: 2958, velocity_limit: 117,
     profile_velocity: 99, profile_acceleration: 100,
     position_p_gain: 800, position_i_gain: 0, position_d_gain: 0, current_limit: 2047}
  - {joint: right_knee, id: 5, model: XM540-W270, direction: 1, homing_offset_ticks: 0,
     min_position_ticks: 1992, max_position_ticks: 3413, velocity_limit: 117,
     profile_velocity: 99, profile_acceleration: 100,
     position_p_gain: 800, position_i_gain: 0, position_d_gain: 0, current_limit: 2047}
  - {joint: right_ankle_pitch, id: 6, model: XM540-W270, direction: 1, homing_offset_ticks: 0,
     min_position_ticks: 1821, max_position_ticks: 2673, velocity_limit: 117,
     profile_velocity: 99, profile_acceleration: 100,
     position_p_gain: 800, position_i_gain: 0, position_d_gain: 0, current_limit: 2047}
  - {joint: waist_yaw, id: 7, model: XM430-W350, direction: 1, homing_offset_ticks: 0,
     min_position_ticks: 1024, max_position_ticks: 3072, velocity_limit: 180,
     profile_velocity: 152, profile_acceleration: 100,
     position_p_gain: 800, position_i_gain: 0, position_d_gain: 0, current_limit: 1193}
  - {joint: waist_pitch, id: 8, model: XM540-W270, direction: 1, homing_offset_ticks: 0,
     min_position_ticks: 1707, max_position_ticks: 2730, velocity_limit: 117,
     profile_velocity: 99, profile_acceleration: 100,
     position_p_gain: 800, position_i_gain: 0, position_d_gain: 0, current_limit: 2047}
  - {joint: waist_roll, id: 9, model: XM540-W270, direction: 1, homing_offset_ticks: 0,
     min_position_ticks: 1593, max_position_ticks: 2503, velocity_limit: 117,
     profile_velocity: 99, profile_acceleration: 100,
     position_p_gain: 800, position_i_gain: 0, position_d_gain: 0, current_limit: 2047}
  - {joint: neck_yaw, id: 10, model: XL430-W250, direction: 1, homing_offset_ticks: 0,
     min_position_ticks: 1138, max_position_ticks: 2958, velocity_limit: 226,
     profile_velocity: 191, profile_acceleration: 100,
     position_p_gain: 640, position_i_gain: 0, position_d_gain: 0}
  - {joint: neck_pitch, id: 11, model: XL430-W250, direction: 1, homing_offset_ticks: 0,
     min_position_ticks: 1707, max_position_ticks: 2503, velocity_limit: 226,
     profile_velocity: 191, profile_acceleration: 100,
     position_p_gain: 640, position_i_gain: 0, position_d_gain: 0}
  - {joint: neck_roll, id: 12, model: XL430-W250, direction: 1, homing_offset_ticks: 0,
     min_position_ticks: 1707, max_position_ticks: 2389, velocity_limit: 226,
     profile_velocity: 191, profile_acceleration: 100,
     position_p_gain: 640, position_i_gain: 0, position_d_gain: 0}
