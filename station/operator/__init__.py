"""The operator's model, without Qt: what the console shows and the trackball moves.

The console widgets only mirror this model and forward user actions to it (napari keeps
its models Qt-free the same way); every test can drive it without a display.
"""
