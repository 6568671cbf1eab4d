"""Pure flight-control math (no sockets, clocks, threads or globals).

One topic per module, in the order of the paper:

- :mod:`.effectiveness` -- rotor map ``B_Om`` (eq. 5), design model and ``B2`` (eq. 6-12, 43)
- :mod:`.sliding_surface` -- integral action and the quadratic-optimal surface (eq. 44-48)
- :mod:`.smc` -- the virtual controller with prefilter and smoothed unit vector (eq. 45, 49)
- :mod:`.allocation` -- effectiveness-weighted pseudo-inverse with a singularity guard (eq. 42)
- :mod:`.fdi` -- rotor-effectiveness estimates from measured rotor speeds (paper §4.1)
- :mod:`.position` -- the x-y PD loop that makes roll and pitch demands (paper §4.1, Fig. 1)
- :mod:`.core` -- the composition the flight controller runs each period
"""
