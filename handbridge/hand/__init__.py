"""hand stage."""
