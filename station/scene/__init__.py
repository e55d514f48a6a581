"""Scene preprocessing: the simulation's database (DEM, orientation, codings, views, bundle).

The stages follow Hügli & Frei (1982): a DEM is read (``dem``), its surface orientation is
computed with Horn's 3x3 method (``orientation``), a view gives every picture pixel its
attributes (``views``: the plan view is the DEM raster itself, a perspective view is rendered
with a depth buffer), the attributes are quantised into 8-bit memory banks (``codings``) and
everything is stored as one scene bundle (``bundle``).
"""
