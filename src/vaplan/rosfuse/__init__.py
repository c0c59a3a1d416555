"""ROSFuse: the microcontroller-to-host sensor bridge (thesis 4.1.8-4.1.15, Algorithm 4.6).

* :mod:`~vaplan.rosfuse.protocol` - packets ``&label,v1,v2,...\\n``, escaping, the Fig. 4.12 message;
* :mod:`~vaplan.rosfuse.config` - the Fig. 4.13 configuration file, errors by line;
* :mod:`~vaplan.rosfuse.bridge` - the pyserial host bridge (reconnects, counts malformed packets);
* :mod:`~vaplan.rosfuse.bus` - publish/subscribe: in-process and Zenoh (ROS 1 and ROS 2: :mod:`vaplan.ros`);
* :mod:`~vaplan.rosfuse.features` - sliding-window features for the probability predictors.

The MCU side is the C library in ``firmware/``; the specification is ``docs/rosfuse.md``.
"""

from vaplan.rosfuse.config import Config, SerialConfig, load_config, parse_config
from vaplan.rosfuse.features import FeatureExtractor
from vaplan.rosfuse.protocol import (
    FLOAT,
    INT,
    MAX_MEMBERS,
    MAX_PACKET,
    STRING,
    Declaration,
    Malformed,
    MalformedPacket,
    Message,
    PacketStream,
    encode,
    escape,
    parse_packet,
    unescape,
)

__all__ = [
    "FLOAT",
    "STRING",
    "INT",
    "MAX_PACKET",
    "MAX_MEMBERS",
    "Config",
    "SerialConfig",
    "Declaration",
    "Message",
    "Malformed",
    "MalformedPacket",
    "PacketStream",
    "FeatureExtractor",
    "encode",
    "escape",
    "unescape",
    "parse_packet",
    "parse_config",
    "load_config",
]
