"""Files: transmission descriptions, MCAP run logs (writing, reading, salvage) and replay."""
