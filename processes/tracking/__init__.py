"""Tracking: skeleton frames in, pointing targets on the table out (DESIGN §1, §3)."""
