"""Reports that combine analyses: the paper's tables, the forced-response study, the main job."""
