"""The emulated display processor: a bit-exact core, a protocol endpoint and a pty server."""
