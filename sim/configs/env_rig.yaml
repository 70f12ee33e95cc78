# Dodge task settings for the servo rig. Reasoning behind the throw ranges: docs/throws.md.
throws:                         # the envelope of a person's throws (docs/throws.md)
  distance_m: [1.5, 4.0]        # horizontal, from the aimed point to the launch point
  azimuth_deg: [-100, 100]      # launch direction seen from the aimed point: 0 front, 90 left
  height_m: [0.2, 2.0]          # launch height: from the floor to above the head
  flight_time_s: [0.3, 1.5]     # flat throws to high lobs; the launch velocity follows
  speed_m_s: [1.0, 15.0]        # launch speeds a person's toss stays within
  radius_m: [0.03, 0.12]
  # Every part; the upper body two to three times as often (a sphere aimed at the neck
  # mostly meets the head or the chest first): the waist and neck can take it out of the
  # way, while the legs, pelvis and lower torso mostly cannot leave a path with the feet
  # fixed (their throws teach where a hit costs least, and the feet's that a throw no
  # motion escapes must not make the body fall: without them it fell on 14 in 900).
  target_parts: [head, neck, chest, left_shoulder, right_shoulder, abdomen, pelvis,
                 left_forearm, right_forearm, left_thigh, right_thigh, left_shin, right_shin,
                 left_foot, right_foot]
  part_weights: [2, 2, 3, 3, 3, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1]
  near_miss_fraction: 0.1       # aimed beside the body: must cause no needless motion
  near_miss_m: [0.05, 0.30]     # how far such a throw stays from the still body
  named: {distance_m: [2.0, 3.0], speed_m_s: 5.0, radius_m: 0.05}  # PART:SIDE throws, the paper's 17
rewards:                        # the paper's terms (sim/rewards.py); two weights differ
  crouch_scale: 3.0
  torso_scale: 1.0
  neck_scale: 0.5
  com_scale: 1.0
  step_weight: 0.25   # the paper's 1 prices the side-shoulder dodge out (hil/policies/MODEL_CARD.md)
  hit_per_rank: 1.0   # head -5 .. feet -1: never worse than a fall, so falling never pays
  fall: -25.0         # the paper's -5; at -10, seeds that dodged most fell on 8-18% of throws at damping x2
  dodge: 5.0
  near_miss_step_scale: 8.0   # moving for a sphere that would miss anyway is needless
episode:
  launch_delay_s: [0.0, 0.0]    # thrown at once: the body holds neutral until it flies anyway
  settle_s: 0.5                 # after a dodge, keep going this long with no sphere
  time_limit_s: 2.5
  pass_clearance_m: 0.25        # a receding sphere this far from every part has passed
  guard_lookahead_s: 0.1        # the balance guard's lookahead, s (sim/balance_guard.py)
