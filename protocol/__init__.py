"""The display-processor protocol, sans-I/O: bytes in, events out (see SPEC.md)."""
