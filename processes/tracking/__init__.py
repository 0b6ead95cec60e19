"""Tracking: skeleton frames in, pointing targets on the table out (docs/tracking.md)."""
