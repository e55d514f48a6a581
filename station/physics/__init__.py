"""Physics of the aspect: sun position, lighting, atmosphere, tone curve, reference renderer.

Everything here is plain float64 arithmetic on the *unquantised* scene attributes, so the
reference renderer (``station.physics.reference``) is the ground truth against which the
device's fixed-point pictures are measured.
"""
