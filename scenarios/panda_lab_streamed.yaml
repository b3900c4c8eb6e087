# scenarios/panda_lab_franka.yaml's arm, motion capture, drives and controller
# (without the pick-up) on a trajectory streamed live: the targets come on
# <prefix>_TARGET from a planner, a teleoperator or apps/target.py, and the
# jerk-limited generator turns them into the reference within the limits
# below (docs/hardware.md, "Four terminals: targets streamed live").  In a
# simulation (apps/simulate.py) the list of targets below is the stream:
# the start held, then a jump of 0.5 m along y at 1 s.
name: panda_lab_streamed
duration: 20.0
robot:
  model: package://example-robot-data/robots/panda_description/urdf/panda.urdf
  end_effector_frame: panda_link8
  initial_positions: [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785]
  disturbance_scale: 0.0
  kinematic_parameters:
    initial_estimate: []
    lower: []
    upper: []
    initial_error: 0.3
    bound_factors: [0.5, 1.5]
  actuation: gravity_excluded
  sensor:
    rate_hz: 120.0
    latency: 0.008
    position_noise: 0.0002
    orientation_noise_deg: 0.1
    dropout_probability: 0.0025
    dropout_mean_duration: 0.03
    frame_offset: [0.003, -0.004, 0.0]  # 5 mm
    frame_rpy_deg: [0.6, -0.8, 0.0]  # a 1.0 deg rotation
    seed: 0
  actuators: {}  # the Panda's own data (docs/bench.md)
trajectory: !Streamed
  max_velocity: 0.1
  max_acceleration: 0.5
  max_jerk: 5.0
  targets:
    - {time: 1.0, position: [0.0, 0.5, 0.0]}
controller: !AdaptiveNn
  null_space_gain: 1.0
  estimator: {gain: [2.0], composite_gain: 50.0}
  sample_rate_hz: 1000.0
  rate_aware_robust_term: true
  pose_prediction: encoders
  pose_filter_time: 0.04  # the anchor filter (docs/blocks.md), its optimum here (measured without the drives)
  estimate_sensor_offset: true
  command_limits: true
  soft_start_time: 0.2
