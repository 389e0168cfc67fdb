"""The transports of :class:`sim_client.transport.Transport`."""

from sim_client.transports.http import HttpTransport, ServiceError

__all__ = ["HttpTransport", "ServiceError"]
