"""The station's programs: the ``station`` command line and every subcommand, the demo, the
figures, the reports and the benchmarks.  Nothing in the library packages imports them."""
