# sim_node: two emulated CiA 402 drives, their DC motors and the platform on a CAN bus
# (DESIGN §3-4). `/**:` applies to the node under any name and namespace.
# Physics is read at start; slope_angle, slope_direction, rolling_resistance,
# traction_coefficient, ground_truth_rate and the frames may also change at run time.
/**:
  ros__parameters:
    can_interface: socketcan    # any python-can interface (virtual: in-process only)
    can_channel: vcan0
    can_bitrate: 1000000        # bit/s
    node_ids: [1, 2]            # roller 1, roller 2
    # EDS of the drives: generic, minimal or vendor (omniball_sim/data), or a path; one entry
    # for both drives or one per node id. rcl reads an empty list as no value, so the
    # default (generic) is spelt out.
    drive_eds: [generic]
    ground_truth_rate: 50.0     # Hz, sim/ground_truth
    odom_frame: odom
    base_frame: base_link
    # Geometry (shared with every node).
    roller_radius: 0.025        # m, R
    roller_angle: 0.7853981633974483  # rad, α = π/4
    ball_radius: 0.075          # m, r
    # Platform (shared with dynamics_node).
    mass_platform: 10.1         # kg (14.1 for the 15 kg of Table 1)
    mass_active_wheel: 0.5      # kg
    mass_passive_wheels: 0.4    # kg
    inertia_robot: 0.6895       # kg·m², paper Eq. 22 form only
    inertia_ball: 0.0125        # kg·m², I_M (paper placeholder)
    inertia_roller: 0.0125      # kg·m², I_W (paper placeholder); the rotor is added to it
    slope_angle: 0.0            # rad, β
    slope_direction: 0.0        # rad, uphill heading in odom
    rolling_resistance: 0.02    # C_rr
    traction_coefficient: 0.8   # μ_T
    active_wheel_load_share: 0.5  # λ
    inertia_form: rolling       # rolling | paper_eq22
    roller_viscous_friction: 0.0  # N·m·s/rad, b: drive-train friction b w at each roller
    roller_coulomb_friction: 0.0  # N·m, c: c tanh(w / 0.5 rad/s) at each roller
    # Drive train (shared with driver_node).
    gear_ratio: 4.0             # motor turns per roller turn
    encoder_increments_per_rev: 4096  # per motor revolution
    rated_torque: 0.12          # N·m at the motor shaft (0x6076 = 120 mN·m)
    # DC motors (24 V, maxon RE 40 class) and the drives' velocity loop.
    motor_resistance: 0.3       # Ω
    motor_inductance: 0.00008   # H (0.08 mH: τ_e = 0.27 ms)
    motor_torque_constant: 0.03  # N·m/A = V·s/rad (no-load 800 rad/s at 24 V)
    motor_rotor_inertia: 0.000014  # kg·m² (140 g·cm²)
    supply_voltage: 24.0        # V
    velocity_loop_kp: 3.5       # A·s/rad at the motor
    velocity_loop_ki: 56.0      # A/rad at the motor
    max_current: 15.0           # A, peak
    # A plant that differs from the model the suite is given: a parameter file whose platform
    # values override the ones above, e.g. config/plant_table1_friction.yaml; "": these.
    plant_params_file: ""
    # The platform's IMU (REP 145) at imu_link; noise and biases of a TDK ICM-42688-P.
    imu_rate: 200.0             # Hz, imu
    imu_frame: imu_link
    imu_x: 0.1                  # m, imu_link in base_link
    imu_y: 0.0                  # m
    imu_z: 0.11                 # m (the top of the body plate)
    imu_yaw: 0.0                # rad
    imu_accel_noise_density: 0.0006865  # m/s²/√Hz (70 µg/√Hz)
    imu_accel_bias: 0.1961      # m/s², bound at start (zero-g offset ±20 mg)
    imu_accel_bias_random_walk: 0.001  # m/s²/√s (an assumption)
    imu_gyro_noise_density: 0.00004887  # rad/s/√Hz (0.0028 °/s/√Hz)
    imu_gyro_bias: 0.008727     # rad/s, bound at start (zero-rate offset ±0.5 °/s)
    imu_gyro_bias_random_walk: 0.00001  # rad/s/√s (an assumption)
    imu_seed: 0
    # Slip on purpose: a wall across odom's x, and a low-friction band (0 / equal: none).
    obstacle_x: 0.0             # m
    obstacle_hold_time: 3.0     # s, then it gives way (0: never)
    patch_start_x: 0.0          # m
    patch_end_x: 0.0            # m
    patch_traction: 0.05        # μ_T on the patch
