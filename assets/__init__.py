"""Robot description files (URDF) packaged with ur3_gym."""
