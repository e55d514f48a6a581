"""Scene preprocessing: the simulation's database (DEM, orientation, codings, views, bundle).

The stages follow Hügli & Frei (1982): a DEM is read (``dem``; the value it yields and the
size limits are ``grid``; ``synthetic`` makes fractal terrain), its surface orientation is
computed with Horn's 3x3 method (``orientation``), a view gives every picture pixel its
attributes (``views``: the plan view is the DEM raster itself, a perspective view is rendered
with a depth buffer), an aerial photograph can be registered and deshaded into albedo
(``registration``, ``photo``), the attributes are quantised into 8-bit memory banks
(``codings``, built on ``quantise`` and the normal ``palette``) and everything is stored as
one scene bundle (``bundle``), whose build reports the time of each of these stages.
"""
