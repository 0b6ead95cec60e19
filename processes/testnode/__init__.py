"""A minimal node for the foundation tests: it echoes every valid message back."""
