# dynamics_node: odometry, feedforward torque and traction margin (DESIGN §1-3).
# `/**:` applies to the node under any name and namespace.
/**:
  ros__parameters:
    # Geometry, shared by all nodes
    roller_radius: 0.025        # m, R: roller radius at the ball contact
    roller_angle: 0.7853981633974483  # rad, α = π/4
    ball_radius: 0.075          # m, r
    # Platform (paper §5.2; mass_platform 14.1 gives the 15 kg of Table 1)
    mass_platform: 10.1         # kg, M_p
    mass_active_wheel: 0.5      # kg, M_RA
    mass_passive_wheels: 0.4    # kg, M_RP
    inertia_robot: 0.6895       # kg·m², I_R (paper_eq22 form only)
    inertia_ball: 0.0125        # kg·m², I_M (the paper's placeholder)
    inertia_roller: 0.0125      # kg·m², I_W at the roller
    slope_angle: 0.0            # rad, β
    slope_direction: 0.0        # rad, uphill heading in odom
    rolling_resistance: 0.02    # C_rr (assumption: rubber on concrete)
    traction_coefficient: 0.8   # μ_T (assumption: dry rubber on concrete)
    active_wheel_load_share: 0.5  # λ (assumption)
    inertia_form: rolling       # rolling | paper_eq22
    roller_viscous_friction: 0.0  # N·m·s/rad, b: drive-train friction b w at each roller
    roller_coulomb_friction: 0.0  # N·m, c: c tanh(w / 0.5 rad/s) at each roller
    # Odometry
    odom_frame: odom
    base_frame: base_link
    use_imu: false              # true: heading from imu (orientation, else yaw rate)
    publish_tf: true            # needs tf2_ros (full Jazzy); logged once when absent
    odom_rate: 50.0             # Hz
    max_measured_roller_speed: 500.0  # rad/s: faster roller motion is a glitch
    # Fixed (omniball_dynamics/sample_checks.py): a joint_states, imu or roller_setpoints stamp
    # more than 0.1 s ahead of this node's clock is refused; a stream refused for its
    # stamps for 1 s is taken again, with an ERROR.
    position_variance_per_metre: 0.0001  # m²/m
    heading_variance_per_metre: 0.0001   # rad²/m while the heading is held
    # The IMU at imu_link (read once at start): where it is, and its accelerometer's
    # errors (defaults: a TDK ICM-42688-P, datasheet DS-000347).
    imu_x: 0.1                  # m, imu_link in base_link
    imu_y: 0.0                  # m
    imu_z: 0.11                 # m (the top of the body plate)
    imu_yaw: 0.0                # rad
    imu_accel_noise_density: 0.0006865  # m/s²/√Hz (70 µg/√Hz), when imu gives no covariance
    imu_accel_bias: 0.1961      # m/s², bound at start (zero-g offset ±20 mg)
    imu_accel_bias_random_walk: 0.001  # m/s²/√s (an assumption: no datasheet gives it)
    # Slip, measured with use_imu: the rollers' velocity against the imu's accelerations.
    # 4σ: a 2-DOF innovation passes it by chance with e^-8 = 3e-4 per sample; 0.1 s of it
    # (10 samples at 100 Hz) after the 0.15 s a late stamp may hide a block in: reported
    # 0.25 s after the block, within the 0.3 s asked.
    slip_gate: 4.0              # σ
    slip_time: 0.1              # s
    roller_velocity_noise: 0.02  # m/s: 2 m/s² × 10 ms of stamp skew between the sensors
    # joint_states stamps may lag their sampling by this much (the driver stamps them when
    # it has the PDOs: 0.23 s measured on a loaded 2-core machine); a block is then found
    # this much later (0.15 + 0.1 s).
    roller_stamp_uncertainty: 0.15  # s
    # Feedforward
    feedforward_accel_time_constant: 0.0  # s, filter on the setpoint derivative; 0 = off
    feedforward_ramp_period: 0.01  # s, 1/control_rate: the drives' line to each setpoint
    use_intra_process_comms: true  # hand messages to nodes of this process directly
