"""uamtool: hybrid visual servoing with hierarchical task composition for aerial manipulators."""

__version__ = "0.1.0"
