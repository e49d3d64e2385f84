"""The world as the console builds it: the composition of the simulated workstation with its devices.

The loop process builds its world from a factory path (``console.sim.client.DEFAULT_WORLD`` names
:func:`console_world`), with the world's parameters as keyword arguments; the device URLs among them
(``slave_link``, ``master_link``) choose the in-process models or devices behind a link. Here, above both
:mod:`console.sim` and :mod:`console.link`, the two meet: the world itself never imports a link.
"""

from __future__ import annotations

from console.devices import sim_devices
from console.sim.liveconfig import LiveConfig
from console.sim.world import World, WorldParams


def console_world(config: LiveConfig | None = None, **params) -> World:
    """A :class:`~console.sim.world.World` of :class:`~console.sim.world.WorldParams` ``params``, its
    devices built from their URLs ("sim", ``udp://HOST:PORT``, ``itp://HOST:PORT``)."""
    p = WorldParams(**params)
    if (p.master_link, p.slave_link) == ("sim", "sim"):
        return World(p, config, devices=sim_devices)
    from console.link.device import link_devices

    return World(p, config, devices=link_devices(p.master_link, p.slave_link))
