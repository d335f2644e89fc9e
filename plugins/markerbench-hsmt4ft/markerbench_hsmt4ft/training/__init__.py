"""Training and export of the HSMT4FT networks (imports torch; the ``train`` extra).

Nothing here is imported at inference time.
"""
