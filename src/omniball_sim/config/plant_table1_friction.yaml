# A plant that is not the configured model (issue 21): the 15 kg robot of the paper's
# Table 1 with drive-train friction, for the simulator alone. Give it to the embedded
# simulator or sim_node with `plant_params_file:=<this file>`; dynamics_node keeps the
# suite's model (11 kg, no friction), as it would on a real robot nobody has identified.
# Only platform parameters are read from this file; the ones it leaves out are the suite's.
/**:
  ros__parameters:
    # Table 1 says 15 kg, §5.2 computes with 10.1 + 0.5 + 0.4 = 11 kg. The ball (0.5 kg)
    # and the four casters (0.4 kg) are parts whose masses §5.2 states; the 4 kg §5.2 leaves
    # out (batteries, wiring, the shock absorber) sit on the body: 15 − 0.9 = 14.1 kg.
    mass_platform: 14.1         # kg, M_p
    mass_active_wheel: 0.5      # kg, M_RA
    mass_passive_wheels: 0.4    # kg, M_RP
    # Drive-train friction at each roller (gear 4:1 to a 24 V, 30 mN·m/A motor whose rated
    # torque 0.12 N·m is 0.48 N·m at the roller):
    # - Coulomb, c = 0.04 N·m (8 % of the rated roller torque): the motor's brushes and
    #   bearings (motors of this class draw some 0.14 A unloaded: 4 mN·m at the shaft,
    #   16 mN·m through the gear), the gearhead's own no-load drag, and the rubber roller's
    #   rolling loss on the ball (a coefficient of 0.01-0.02 on the ~40 N each roller
    #   presses with, λ M g = 74 N shared by two, at the 25 mm radius: 0.01-0.02 N·m).
    # - viscous, b = 0.001 N·m·s/rad: grease churning in the gearhead and the rubber's
    #   hysteresis, growing with speed: 0.028 N·m at 1 m/s straight ahead (28 rad/s),
    #   0.085 N·m at the 3 m/s of Table 1 (18 % of the rated roller torque).
    # At 1 m/s the friction (0.068 N·m per roller) exceeds the rolling resistance's torque
    # (C_rr M g R cos α = 0.052 N·m): it is this plant's largest steady load, as on many
    # real robots, and the suite's model (11 kg, no friction: 0.038 N·m) predicts under a
    # third of the 0.120 N·m the drives need.
    roller_viscous_friction: 0.001  # N·m·s/rad, b
    roller_coulomb_friction: 0.04   # N·m, c (σ = tanh(w / 0.5 rad/s))
