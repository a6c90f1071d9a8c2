"""Analysis of the game: kinematic regions and theory (paper §4), and the exact oracle."""
