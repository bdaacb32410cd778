"""Interaction records and the paper's user-study statistics (``nvp-hri study``)."""
