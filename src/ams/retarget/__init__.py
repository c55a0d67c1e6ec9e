"""Human MoCap → G1 clips: per-limb scaling, warm-started IK (mink), floor from the data,
feasibility filter. ``ams retarget`` drives it; ``StreamRetargeter`` serves landmark streams.
"""
