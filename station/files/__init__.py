"""Files: the one safe way to write an output (``atomic``), NumPy files read without
trusting their headers (``arrays``), and images and tables (``images``)."""
