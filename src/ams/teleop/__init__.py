"""RGB-camera teleoperation: video or webcam → 3D human pose (MediaPipe) → the streaming
retargeter → reference frames → the student policy stepping the G1 in MuJoCo."""
