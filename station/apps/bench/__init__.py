"""Benchmarks of the station and the device it drives (``station bench ...``).

Every one measures through ``harness``: subject and baseline in turns, medians, paired
ratios, one table formatter and one JSON writer.
"""
