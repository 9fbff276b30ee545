"""lff_bringup."""
