"""The ground station's link to the vehicles: one interface, in-process or over MAVLink/UDP.

``base`` defines what the GCS-side stack sees each tick (``TickData``) and the ``Link``
interface; ``inproc`` drives a ``World`` by direct calls. The MAVLink implementation lives beside
them and gives the same ``TickData`` for the same seed.
"""
