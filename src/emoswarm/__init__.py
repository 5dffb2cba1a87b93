"""emoswarm."""
