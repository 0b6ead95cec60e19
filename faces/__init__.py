"""placemate: faces. The robot's face library, drawn with OpenCV (see `faces.library`)."""
