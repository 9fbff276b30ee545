"""lff_slave."""
