"""Demonstrations built from the library: each runs one path of the data flow end to end."""
