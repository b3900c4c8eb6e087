# scenarios/panda_lab.yaml for drake-franka-driver's bench (docs/hardware.md,
# "Three terminals"): the same arm, sensor, drives and pick-up, without the
# paper's disturbance tau_ed.  Written for the PUMA (5 cos(pi t / 2) N m on
# joint 1, and on joints 2 and 3), it starts as a step of 5, 1 and 2 N m at
# t = 0, which the controller's 0.2 s soft start lets through: in the diagram
# the Panda's light mode (joints 1 and 3 turning against each other) reaches
# 1.56 rad/s within 45 ms, 72 % of joint 1's 2.175 rad/s limit, and over LCM,
# with the answers of a loaded machine one or two ticks late, a velocity reflex
# at 0.3 s; without it the joints stay under 0.04 rad/s.  A real arm never
# sees that step.
#
# Along this path the shoulder passes theta_2 = 0, where joints 1 and 3 line
# up and their light mode stiffens (h lambda_max 0.240 at the start, 0.596 at
# 15.7 s); on the Franka the controller caps K1's modes at every sample
# (docs/sampling.md, "Along the path").  Run it with --delay-budget 2 on a
# shared PC (docs/hardware.md, "Three terminals").
name: panda_lab_franka
duration: 30.0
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
  pickup:
    mass: 2.0
    position: [0.0, 0.0, 0.05]
    time: 10.0
# The path begins at the measured pose (the soft start's reference: no offset
# and no turn at t = 0; scenarios/panda.yaml starts 9 cm and 45 deg away, a step
# that the drives' limits turn into a divergence at 1.45 s).
trajectory: !Sinusoid
  relative_to_start: true
  center: [0.0, 0.0, 0.0]
  amplitude: [0.1, 0.1, 0.1]
  frequency: 0.1
  ramp_rate: 0.01
  orientation:
    wxyz: [1.0, 0.0, 0.0, 0.0]
    rocking_axis: [0.0, 0.0, 1.0]
    rocking_amplitude: 0.3490658503988659
    rocking_frequency: 0.5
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
