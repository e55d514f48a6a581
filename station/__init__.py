"""The host of the aspect-simulation station."""
