"""How the station reaches a device: the serial link, the video output, a local device process.

``link`` (one reader per port, sessions, resends) with ``bulk`` (commands cut into chunks)
and ``pacing`` (chunk sizes and timeouts from what the line shows), ``video``,
``device_process`` (``devicesim serve`` and ``devicesim line`` run as programs) and
``connect``.  Everything here moves bytes and keeps time; nothing knows what a scene or an
aspect is.
"""
