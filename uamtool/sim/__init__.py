"""uamtool.sim."""
