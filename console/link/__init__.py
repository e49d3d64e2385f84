"""Device links: the same loop drives simulated devices or real ones over UDP.

``make_master(url, ...)`` / ``make_slave(url, ...)`` build a device from its URL: ``sim`` (the in-process
models), ``udp://HOST:PORT`` (the console's wire protocol, PROTOCOL.md in this package) or
``itp://HOST:PORT`` (the Raven II's Interoperable Teleoperation Protocol). ``python -m console emulate``
runs the simulated devices behind either protocol in their own process.
"""

from console.link.device import Linked, MasterDevice, SlaveDevice, make_master, make_slave
from console.link.url import LinkUrl, parse_link_url

__all__ = ["LinkUrl", "Linked", "MasterDevice", "SlaveDevice", "make_master", "make_slave", "parse_link_url"]
