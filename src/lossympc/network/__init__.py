"""Network models: packet-reception channels, their typed specification (:class:`ChannelSpec`)
and the actuator buffer (thesis Sec. 2.2, 2.4)."""

from lossympc.network.buffer import ActuatorBuffer, ActuatorBufferError, ControlPacket, Source
from lossympc.network.channels import (
    BOUNDED_DEFAULT_P,
    Bernoulli,
    Bounded,
    Channel,
    ChannelError,
    ChannelSpecError,
    DoS,
    GilbertElliott,
    Perfect,
    Trace,
    TraceFileError,
    channel_from_spec,
    drop_rate,
    respects_bounds,
    run_lengths,
)
from lossympc.network.spec import (
    CHANNEL_MODELS,
    ChannelKey,
    ChannelModel,
    ChannelSpec,
    channel_design_bounds,
)

__all__ = [
    "BOUNDED_DEFAULT_P",
    "CHANNEL_MODELS",
    "ActuatorBuffer",
    "ActuatorBufferError",
    "Bernoulli",
    "Bounded",
    "Channel",
    "ChannelError",
    "ChannelKey",
    "ChannelModel",
    "ChannelSpec",
    "ChannelSpecError",
    "ControlPacket",
    "DoS",
    "GilbertElliott",
    "Perfect",
    "Source",
    "Trace",
    "TraceFileError",
    "channel_design_bounds",
    "channel_from_spec",
    "drop_rate",
    "respects_bounds",
    "run_lengths",
]
