"""lff_channel."""
