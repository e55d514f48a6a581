"""How the station reaches a device: the serial link, the video output, a local device process.

Everything here moves bytes and keeps time; nothing knows what a scene or an aspect is.
"""
