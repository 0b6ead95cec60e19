"""placemate: a robot runtime for collaborative placement."""
