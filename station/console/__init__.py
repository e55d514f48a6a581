"""The operator console (PySide6 + pyqtgraph): the only package that imports Qt."""
