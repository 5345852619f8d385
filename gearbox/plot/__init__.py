"""Drawing results and run logs with matplotlib."""
