"""The run folder: its layout, of which ``RunFolder`` is the one owner."""
