"""uamtool.vision."""
