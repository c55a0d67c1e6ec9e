"""The real-G1 bridge: Unitree's low-level protocol over CycloneDDS 0.10.2 (`protocol`,
`dds`), a MuJoCo process that speaks it (`robot_sim`) and the deployment controller
(`controller`) that drives it or the real robot."""
