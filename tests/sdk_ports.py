"""The Dynamixel SDK's port for tests that talk to the servo emulator as a third-party client."""

from __future__ import annotations

from dynamixel_sdk import PortHandler


class PatientPortHandler(PortHandler):
    """The SDK's own port, but it waits up to 1 s for a status packet: the emulator is a
    process on a shared host, and one that answers after the SDK's 34 ms leaves its reply to be
    taken for the next instruction's (the SDK matches replies by ID only), which shifts every
    read after it. What is tested here is what the servos answer, not how fast."""

    def setPacketTimeout(self, packet_length):
        super().setPacketTimeout(packet_length)
        self.packet_timeout = max(self.packet_timeout, 1000.0)
