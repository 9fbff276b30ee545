"""lff_master."""
