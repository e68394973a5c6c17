# Planar five-link biped of Table I of the paper (SI units).
# Links: 1 stance shank, 2 stance thigh, 3 torso, 4 swing thigh, 5 swing shank
# (l4 = l2, l5 = l1). `com` is the distance of the link's centre of mass from its
# lower joint (shank: from the tip; thigh: from the knee; torso: from the hip);
# `inertia` is the moment of inertia about the centre of mass, about the axis
# normal to the sagittal plane.
name: paper_five_link
gravity: 9.81           # m/s^2
hip_half_width: 0.09    # m, each hip from the mid-plane (not from the paper: the
                        # model is planar; URDF, MuJoCo model, lateral ZMP)
torso:
  mass: 14.79           # kg
  inertia: 3.30e-2      # kg m^2
  length: 0.486         # m
  com: 0.282            # m, from the hip
thigh:
  mass: 5.28
  inertia: 3.30e-2
  length: 0.302
  com: 0.236            # m, from the knee
shank:
  mass: 2.23
  inertia: 3.30e-2
  length: 0.332
  com: 0.189            # m, from the tip (point foot)
