# The paper's gait (Section 3) plus documented defaults for what it leaves open.
# Read by the gait_server node (--ros-args --params-file config/gait.yaml), by the
# `biped-gait` CLI and by the tests: one file, one set of names.
gait_server:
  ros__parameters:
    step_length: 0.72               # S_L [m]   (paper)
    single_support_duration: 0.6    # T_S [s]   (paper)
    double_support_duration: 0.1    # T_D [s]   (paper)
    swing_clearance: 0.05           # H_m [m]   (paper)
    swing_clearance_x: 0.0          # S_m [m]   (paper)
    # Not given by the paper (see docs/paper-mapping.md):
    # H_h: 94 % of the leg reach at the widest posture (hip 0.206 m from a tip).
    hip_height: 0.56                # H_h [m]
    # S_s0 = S_D0 = S_L T_S / (4 (T_S + T_D)): the hip covers each phase at the
    # gait's mean speed, and sits mid-way between the feet in double support.
    hip_offset_single: 0.154        # S_s0 [m]
    hip_offset_double: 0.154        # S_D0 [m]
    # V_h1, V_h2: 'auto' = chosen to maximise the double-support ZMP margin.
    hip_velocity_start: auto        # V_h1 [m/s]
    hip_velocity_junction: auto     # V_h2 [m/s]
    friction_coefficient: 0.8       # mu [-]
