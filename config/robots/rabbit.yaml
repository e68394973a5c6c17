# RABBIT-like planar five-link biped (SI units).
# Masses, lengths, inertias and centre-of-mass positions as published for the
# RABBIT testbed (Chevallereau et al., "RABBIT: a testbed for advanced control
# theory", IEEE Control Systems Magazine 23(5), 2003). That paper gives the
# femur CoM from the hip (0.163 m) and the tibia CoM from the knee (0.128 m);
# here, as in config/robot.yaml, `com` is measured from the link's lower joint:
# thigh 0.4 - 0.163 = 0.237 m from the knee, shank 0.4 - 0.128 = 0.272 m from
# the tip. RABBIT itself has no ankle actuators; this preset keeps the paper's
# assumption of a torque at the stance tip.
name: rabbit
gravity: 9.81
hip_half_width: 0.09    # m, each hip from the mid-plane (not from the paper: the
                        # model is planar; URDF, MuJoCo model, lateral ZMP)
torso:
  mass: 12.0
  inertia: 1.33
  length: 0.625
  com: 0.2
thigh:
  mass: 6.8
  inertia: 0.47
  length: 0.4
  com: 0.237
shank:
  mass: 3.2
  inertia: 0.20
  length: 0.4
  com: 0.272
