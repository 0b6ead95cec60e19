"""placemate: processes."""
