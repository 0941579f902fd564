"""`CanConfig`: what a command line or a ready file says about a CAN bus.

`CanConfig.resolve` fills what it leaves open from python-can's own configuration
(``CAN_INTERFACE`` / ``CAN_CHANNEL`` / ``CAN_BITRATE``, ``~/.canrc``, ``can.ini``):
``socketcan`` on ``vcan0`` or ``can0``, ``slcan`` on a USB adapter's tty, ``socketcand``,
``pcan``, ``kvaser``, ... python-can is loaded only then, so that a serial host never
loads it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from protocol.can import DEFAULT_BITRATE, DEFAULT_BOARD_NODE

from .base import LinkError


@dataclass(frozen=True)
class CanConfig:
    """What was said about the CAN bus; None leaves it to python-can's configuration.

    ``node`` is the boards' node number (1 … 15), ``node_given`` whether it was said (a
    ready file's node must then match it); ``options`` further python-can interface
    arguments; ``log`` a python-can log file for every frame."""

    interface: str | None = None
    channel: str | None = None
    bitrate: int | None = None
    node: int = DEFAULT_BOARD_NODE
    node_given: bool = False
    options: dict = field(default_factory=dict)
    config_file: str | None = None
    log: str | None = None

    @property
    def any_given(self) -> bool:
        """Whether anything at all was said about CAN."""
        return self != CanConfig()

    @property
    def names_a_bus(self) -> bool:
        """Whether an interface, channel or configuration file was named."""
        return (self.interface is not None or self.channel is not None
                or self.config_file is not None)

    def resolve(self) -> dict:
        """The python-can bus configuration: these values first, then python-can's own
        sources; raises `LinkError` if no interface or channel is named anywhere."""
        given = dict(self.options)
        for key, value in (("interface", self.interface), ("channel", self.channel),
                           ("bitrate", self.bitrate)):
            if value is not None:
                given[key] = value
        missing = LinkError("no CAN interface given: use --can-interface (socketcan, slcan, "
                            "socketcand, pcan, kvaser, ...) or set CAN_INTERFACE")
        import can

        try:
            config = dict(can.util.load_config(path=self.config_file, config=given))
        except can.CanInterfaceNotImplementedError as exc:
            if '"None"' in str(exc):  # nothing named it: neither these values nor python-can's config
                raise missing from None
            known = ", ".join(sorted(can.VALID_INTERFACES))
            raise LinkError(f"unknown CAN interface {given.get('interface')!r} (python-can knows "
                            f"{known})") from None
        except ValueError as exc:
            raise LinkError(f"CAN configuration: {exc}") from None
        if not config.get("interface"):
            raise missing
        if config.get("channel") in (None, ""):
            raise LinkError(f"no CAN channel given for interface {config['interface']!r}: "
                            "use --can-channel (vcan0, can0, /dev/ttyACM0, ...) or set CAN_CHANNEL")
        config.setdefault("bitrate", DEFAULT_BITRATE)
        return config


__all__ = ["CanConfig"]
