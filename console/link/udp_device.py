"""What the console's UDP master and slave share: the enable/hold switch and the health report.

Both build on the devices' shared state (MasterReading, SlaveCommand) and mix this in; they set ``ROLE``,
``url``, ``_link`` (a :class:`~console.link.client.LinkClient`), ``_hold_requested``, ``device_state`` and
``device_faults``, and provide ``_adopt(telemetry)``.
"""

from __future__ import annotations

from collections.abc import Callable

from console.link.client import LinkClient
from console.link.hold import HoldSwitch
from console.link.wire import Datagram, DeviceState, Fault


class UdpDeviceMixin(HoldSwitch):
    ROLE = "device"
    # Set by the device (declared only, no class value): see the module's docstring.
    url: str
    _link: LinkClient
    device_state: int  # the device's code as sent, a DeviceState
    device_faults: int
    _adopt: Callable[[Datagram | None], None]

    def _health_extra(self) -> dict:
        """Role-specific fields of :meth:`link_health`."""
        return {}

    def link_health(self) -> dict:
        self._adopt(self._link.poll())  # judge the link by what has arrived, not by when the loop last read
        return self._link.health(
            {
                "role": self.ROLE,
                "url": self.url,
                "device_state": DeviceState(self.device_state).name.lower(),
                "device_faults": Fault.names(self.device_faults),
                **self._health_extra(),
            }
        )
