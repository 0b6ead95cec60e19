"""The arm process: hover, place and home on a real or simulated arm."""
