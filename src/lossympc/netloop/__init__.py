"""The controller over a real network: plant and controller as UDP peers on 127.0.0.1.

- :mod:`~lossympc.netloop.packet`: the authenticated binary datagram format and decoder;
- :mod:`~lossympc.netloop.service`: the controller as a UDP service (``lossympc serve``);
- :mod:`~lossympc.netloop.plant`: the real-time plant with its actuator buffer and the
  lossy links built in on both paths (``lossympc plant``);
- :mod:`~lossympc.netloop.hil`: both as processes, and the guarantees checked on the log
  (``lossympc hil``).

See docs/network.md.
"""
