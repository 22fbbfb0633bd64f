"""The shared sky (issue 28): obstacles, gates and several vehicles in one MuJoCo world.

:mod:`.world` reads and checks a world (:class:`~.world.World`), :mod:`.mjcf` builds its one
MuJoCo model, :mod:`.run` flies it (:func:`~.run.run_sky`), :mod:`.metrics` sums it up.
"""
