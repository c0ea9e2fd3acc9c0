"""uamtool.replay."""
