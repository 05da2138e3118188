"""Parse connection strings as users type them (MAVProxy / mavutil style).

======================  ===========================================================
``tcp:HOST:PORT``       TCP client; reconnects (ArduPilot SITL serves 5760 + 10*I)
``udpin:HOST:PORT``     listen for UDP on HOST:PORT, answer whoever sent last
``udp:HOST:PORT``       same as ``udpin`` (mavutil's meaning)
``udpout:HOST:PORT``    send UDP to HOST:PORT, receive the replies on our own port
``serial:DEVICE:BAUD``  serial port (``serial:/dev/ttyUSB0:57600``); BAUD defaults to 57600
======================  ===========================================================

``tcp://host:port`` (with slashes) is accepted too.
"""

from __future__ import annotations

import dataclasses

__all__ = ["URL_KINDS", "Endpoint", "parse_url"]

#: Connection kinds :func:`parse_url` understands.
URL_KINDS = ("tcp", "udpin", "udpout", "serial")


@dataclasses.dataclass(frozen=True, slots=True)
class Endpoint:
    """A parsed connection string.

    Attributes
    ----------
    kind : str
        One of :data:`URL_KINDS`.
    host : str
        Host or address (empty for serial).
    port : int
        TCP/UDP port (0 for serial).
    device : str
        Serial device path (empty otherwise).
    baud : int
        Serial baud rate (0 otherwise).
    """

    kind: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"serial:{self.device}:{self.baud}"
        return f"{self.kind}:{self.host}:{self.port}"


def _host_port(rest: str, url: str) -> tuple[str, int]:
    host, sep, port_s = rest.rpartition(":")
    if not sep or not host:
        raise ValueError(f"connection string {url!r}: expected HOST:PORT after the scheme")
    try:
        port = int(port_s)
    except ValueError:
        raise ValueError(f"connection string {url!r}: port {port_s!r} is not a number") from None
    if not 0 < port < 65536:
        raise ValueError(f"connection string {url!r}: port {port} out of range 1-65535")
    return host.strip("[]"), port


def parse_url(url: str) -> Endpoint:
    """Parse a connection string into an :class:`Endpoint`.

    Parameters
    ----------
    url : str
        For example ``"tcp:127.0.0.1:5760"`` or ``"serial:/dev/ttyACM0:115200"``.

    Returns
    -------
    Endpoint

    Raises
    ------
    ValueError
        With a message naming the string and what is wrong with it.

    Examples
    --------
    >>> parse_url("tcp:127.0.0.1:5760")
    Endpoint(kind='tcp', host='127.0.0.1', port=5760, device='', baud=0)
    >>> parse_url("udp:0.0.0.0:14550").kind
    'udpin'
    >>> parse_url("serial:/dev/ttyUSB0:57600").baud
    57600
    """
    scheme, sep, rest = url.strip().partition(":")
    scheme = scheme.lower()
    if not sep:
        raise ValueError(f"connection string {url!r}: expected SCHEME:..., schemes: "
                         "tcp, udpin, udp, udpout, serial")
    rest = rest.removeprefix("//")
    if scheme == "udp":
        scheme = "udpin"
    if scheme in ("tcp", "udpin", "udpout"):
        host, port = _host_port(rest, url)
        return Endpoint(scheme, host=host, port=port)
    if scheme == "serial":
        device, sep2, baud_s = rest.rpartition(":")
        if not sep2 or not baud_s.isdigit():
            device, baud_s = rest, "57600"
        if not device:
            raise ValueError(f"connection string {url!r}: missing serial device")
        return Endpoint("serial", device=device, baud=int(baud_s))
    raise ValueError(f"connection string {url!r}: unknown scheme {scheme!r} "
                     "(use tcp, udpin, udp, udpout or serial)")
