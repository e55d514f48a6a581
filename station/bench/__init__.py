"""Benchmarks of the station and the device it drives (``station bench ...``)."""
