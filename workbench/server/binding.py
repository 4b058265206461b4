"""Whether ``serve`` can listen where it was asked to, checked before the server starts.

viser's own start-up tries the next port when one is busy and, for an address that is not on this
machine, retries a thousand ports and then waits for ever. ``serve`` checks the address first, so
a busy port or a foreign address ends in one line that says what to do. (Another program may
still take the port between this check and viser's bind: viser then moves on, as before.)
"""

from __future__ import annotations

import errno
import socket


def check_bindable(host: str, port: int) -> None:
    """Bind and release ``(host, port)`` as the server will; a ValueError says why it cannot.

    Parameters
    ----------
    host : the ``--host`` address or name
    port : the ``--port``; 0 (any free port) only checks the address

    Raises
    ------
    ValueError
        For an unknown host name, an address that is not this machine's, or a port in use.
    """
    try:
        addresses = socket.getaddrinfo(host or None, port, type=socket.SOCK_STREAM,
                                       flags=socket.AI_PASSIVE)
    except socket.gaierror as error:
        raise ValueError(f"--host {host!r} is not a known host name or address ({error.strerror})") from None
    for family, kind, protocol, _, address in addresses:
        with socket.socket(family, kind, protocol) as probe:
            # As the server's own socket: a port left in TIME_WAIT by a stopped server is free.
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                probe.bind(address)
            except OSError as error:
                raise ValueError(_why(host, port, error)) from None


def _why(host: str, port: int, error: OSError) -> str:
    if error.errno == errno.EADDRINUSE:
        return (f"port {port} on {host} is in use by another program; stop it, choose another "
                "--port, or give --port 0 for any free port")
    if error.errno == errno.EADDRNOTAVAIL:
        return (f"cannot listen on {host}: it is not an address of this machine; use --host "
                "127.0.0.1 (this machine only) or 0.0.0.0 (every interface)")
    if error.errno == errno.EACCES:
        return f"port {port} needs more privileges; use a port of 1024 or more"
    return f"cannot listen on {host} port {port}: {error.strerror}"
