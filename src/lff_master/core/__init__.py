"""lff_master/core."""
