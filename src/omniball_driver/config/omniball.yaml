# The whole omniball suite in one file: every node reads the parameters it declares and
# ignores the rest (DESIGN §1). Used by `make run`, `bringup` and launch/omniball.launch.py.
/**:
  ros__parameters:
    # Geometry, shared by all nodes
    roller_radius: 0.025
    roller_angle: 0.7853981633974483
    ball_radius: 0.075
    # All nodes: messages between nodes of one process (bringup) are handed over directly
    use_intra_process_comms: true
    # cmd_vel_node
    max_linear_speed: 3.0
    max_linear_accel: 2.0
    max_roller_speed: 150.0
    cmd_vel_timeout: 0.5
    publish_rate: 100.0         # Hz: a setpoint each SYNC period (control_rate)
    cmd_vel_type: auto
    yaw_joint: ""
    max_yaw_rate: 1.0           # rad/s: the yaw axis's own limits, when yaw_joint is set
    max_yaw_accel: 2.0          # rad/s^2
    # driver_node (DESIGN §1, §4)
    can_interface: socketcan    # python-can interface; "virtual" runs the embedded simulator
    can_channel: can0
    can_bitrate: 1000000        # bit/s
    node_ids: [1, 2]            # drives of roller_1_joint, roller_2_joint
    control_rate: 100.0         # Hz: SYNC, RPDO refresh, joint_states
    velocity_mode: cyclic_sync_velocity  # drives interpolate each SYNC's target; or profile_velocity
    encoder_increments_per_rev: 4096
    gear_ratio: 4.0             # motor : roller turns
    rated_torque: 0.12          # N·m at the motor shaft (0x6076)
    can_log_file: ""            # .log .asc .blf .csv; empty: off
    fallback_to_sim: true       # no bus → embedded simulator, loudly (sim:=auto; false: wait for it)
    control_process: false      # true: bus, control loop and simulator in a process of their own
    setpoint_timeout: 0.5       # s
    enable_on_start: true       # enable once both drives are up after start-up
    auto_enable: false          # after a fault or lost drive: wait for ~/enable
    boot_timeout: 0.2           # s per SDO answer
    boot_tries: 3
    heartbeat_period: 0.1       # s
    heartbeat_timeout: 0.35     # s
    master_node_id: 127
    master_timeout: 0.3         # s
    drive_eds: [generic]        # EDS/DCF: one, or one per drive; a path or generic/minimal/vendor
    require_master_watch: true  # enable only drives that notice a dead master
    control_thread_priority: 0  # SCHED_FIFO 1-99 where allowed; 0: off
    # Platform (dynamics_node and the simulator; paper §5.2; mass_platform 14.1 → 15 kg)
    mass_platform: 10.1
    mass_active_wheel: 0.5
    mass_passive_wheels: 0.4
    inertia_robot: 0.6895
    inertia_ball: 0.0125
    inertia_roller: 0.0125
    slope_angle: 0.0
    slope_direction: 0.0
    rolling_resistance: 0.02
    traction_coefficient: 0.8
    active_wheel_load_share: 0.5
    inertia_form: rolling
    roller_viscous_friction: 0.0  # N·m·s/rad: drive-train friction b w at each roller
    roller_coulomb_friction: 0.0  # N·m: c tanh(w / 0.5 rad/s) at each roller
    # dynamics_node
    odom_frame: odom
    base_frame: base_link
    use_imu: false
    publish_tf: true
    odom_rate: 50.0
    max_measured_roller_speed: 500.0
    position_variance_per_metre: 0.0001
    heading_variance_per_metre: 0.0001
    feedforward_accel_time_constant: 0.0  # s: no filter where the drives interpolate
    feedforward_ramp_period: 0.01  # s: 1/control_rate, the drives' line to each target
    # The IMU at imu_link (dynamics_node; its errors: a TDK ICM-42688-P) and slip
    imu_x: 0.1                  # m, imu_link in base_link
    imu_y: 0.0                  # m
    imu_z: 0.11                 # m
    imu_yaw: 0.0                # rad
    imu_accel_noise_density: 0.0006865  # m/s²/√Hz (70 µg/√Hz)
    imu_accel_bias: 0.1961      # m/s², bound at start (zero-g offset ±20 mg)
    imu_accel_bias_random_walk: 0.001  # m/s²/√s (an assumption)
    slip_gate: 4.0              # σ of the rollers' and the imu's disagreement
    slip_time: 0.1              # s it must last
    roller_velocity_noise: 0.02  # m/s, J w as a measurement of the platform's velocity
    roller_stamp_uncertainty: 0.15  # s, joint_states stamp behind its sampling
    # Embedded simulator: DC motors and the drives' velocity loop
    motor_resistance: 0.3       # ohm
    motor_inductance: 8.0e-05   # H
    motor_torque_constant: 0.03 # N·m/A
    motor_rotor_inertia: 1.4e-05  # kg·m²
    supply_voltage: 24.0        # V
    velocity_loop_kp: 3.5       # A·s/rad
    velocity_loop_ki: 56.0      # A/rad
    max_current: 15.0           # A
    plant_params_file: ""       # platform values of the simulated robot alone; "": these
    # Embedded simulator: the platform's IMU (REP 145), its noise and biases those of a TDK
    # ICM-42688-P, and a floor that makes the ball slip on purpose (0: none)
    imu_rate: 200.0             # Hz, imu
    imu_frame: imu_link
    imu_gyro_noise_density: 0.00004887  # rad/s/√Hz (0.0028 °/s/√Hz)
    imu_gyro_bias: 0.008727     # rad/s, bound at start (zero-rate offset ±0.5 °/s)
    imu_gyro_bias_random_walk: 0.00001  # rad/s/√s (an assumption)
    imu_seed: 0
    obstacle_x: 0.0             # m, a wall across odom's x that holds the platform
    obstacle_hold_time: 3.0     # s, then it gives way (0: never)
    patch_start_x: 0.0          # m, a low-friction patch from here …
    patch_end_x: 0.0            # m, … to here (equal: none)
    patch_traction: 0.05        # μ_T on the patch
