"""uamtool.control."""
