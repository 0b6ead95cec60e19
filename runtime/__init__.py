"""placemate: runtime."""
