"""The franka_sim process: franky-sim's MuJoCo FR3 serving libfranka's protocol on loopback."""
