"""Human MoCap → G1 clips: per-limb scaling, warm-started IK (mink), floor from the data,
feasibility filter. ``ams retarget`` drives it; ``StreamRetargeter`` serves landmark streams.
"""

# The recipe `ams retarget` and `ams demo` build libraries with. The balance filter is on:
# without it a retargeted clip can need a centre of pressure outside its soles. Froude time
# with free-fall flights stays opt-in: in three paired 60-minute hours it tracked 24 of 27
# clips against 22, but in `make demo`'s paired 20 minutes 2 of 9 against 4 of 10 (its
# walking pieces 15 % faster); docs/experiments.md, "Froude time".
FROUDE_TIME = False  # time scaled by √(body scale), as lengths are: jumps fall at g
BALLISTIC_FLIGHTS = False  # no ground force while no foot is labelled down
BALANCE_FILTER = True  # the pelvis shifted until the soles can carry the motion
