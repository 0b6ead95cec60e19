"""placemate: drivers."""
