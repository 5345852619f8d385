"""The gearbox command line."""
