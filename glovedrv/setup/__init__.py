"""``glovedrv setup``: the steps that build a user's profile (camera calibration, marker colours, hand, tables)."""
