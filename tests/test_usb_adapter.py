"""The USB adapter's latency timer check, on a fake sysfs tree (the driver's own use of it,
on the emulator's pseudo-terminal, is in test_leader_emulator)."""

from __future__ import annotations

import errno

import pytest

from modpack.leader import usb_adapter
from modpack.leader.usb_adapter import AdapterLatencyError, ensure_latency, latency_file


@pytest.fixture
def adapter(tmp_path):
    """/dev/serial/by-id/usb-FTDI_... -> ttyUSB0, with ftdi_sio's latency_timer at 16 ms."""
    dev = tmp_path / "dev"
    (dev / "serial" / "by-id").mkdir(parents=True)
    tty = dev / "ttyUSB0"
    tty.write_text("")
    link = dev / "serial" / "by-id" / "usb-FTDI_USB__-__Serial_Converter_FT6Z5XYZ-if00-port0"
    link.symlink_to(tty)
    sysfs = tmp_path / "sys"
    timer = sysfs / "ttyUSB0" / "latency_timer"
    timer.parent.mkdir(parents=True)
    timer.write_text("16\n")
    return str(link), sysfs, timer


def test_a_by_id_link_finds_its_ttyusb_timer(adapter):
    port, sysfs, timer = adapter
    assert latency_file(port, sysfs) == timer


def test_the_low_latency_mode_comes_first(adapter):
    port, sysfs, timer = adapter
    calls = []

    def low_latency():  # what ftdi_sio does on TIOCSSERIAL with ASYNC_LOW_LATENCY
        calls.append(1)
        timer.write_text("1\n")

    assert ensure_latency(port, 4.0, low_latency, sysfs) == "ttyUSB0 USB latency 16 -> 1 ms (low-latency mode)"
    assert calls == [1]


def test_a_port_without_the_ioctl_falls_back_to_the_sysfs_file(adapter):
    port, sysfs, timer = adapter

    def no_ioctl():
        raise ValueError("Failed to update ASYNC_LOW_LATENCY flag to True: [Errno 25] Inappropriate ioctl")

    assert ensure_latency(port, 4.0, no_ioctl, sysfs) == "ttyUSB0 USB latency 16 -> 1 ms"
    assert timer.read_text().strip() == "1"


def test_a_long_timer_is_lowered_to_1_ms(adapter):
    port, sysfs, timer = adapter
    assert ensure_latency(port, 4.0, sysfs=sysfs) == "ttyUSB0 USB latency 16 -> 1 ms"
    assert timer.read_text().strip() == "1"
    assert ensure_latency(port, 4.0, sysfs=sysfs) is None  # nothing left to do


def test_a_timer_within_the_assumed_latency_is_left_alone(adapter):
    port, sysfs, timer = adapter
    assert ensure_latency(port, 16.0, sysfs=sysfs) is None
    assert timer.read_text().strip() == "16"


def test_a_1_ms_timer_is_fast_enough_for_any_assumed_latency(adapter):
    port, sysfs, timer = adapter
    timer.write_text("1\n")
    assert ensure_latency(port, 0.5, sysfs=sysfs) is None  # modules.arms.latency_timer=0.5: the chip's floor is 1


def test_ports_without_a_timer_are_left_alone(tmp_path):
    assert ensure_latency("/dev/pts/7", 1.0, sysfs=tmp_path) is None  # a pty (the emulator)
    assert ensure_latency("/dev/ttyACM0", 1.0, sysfs=tmp_path) is None  # CDC-ACM: no latency timer


def test_an_unreadable_timer_is_not_guessed_at(adapter):
    port, sysfs, timer = adapter
    timer.write_text("fast\n")
    assert ensure_latency(port, 1.0, sysfs=sysfs) is None


def test_a_timer_that_cannot_be_lowered_is_one_line_with_the_fix(adapter, monkeypatch):
    port, sysfs, timer = adapter

    def refuse(path):
        raise PermissionError(errno.EACCES, "Permission denied", str(path))

    monkeypatch.setattr(usb_adapter, "_lower", refuse)
    with pytest.raises(AdapterLatencyError) as err:
        ensure_latency(port, 4.0, sysfs=sysfs)
    line = str(err.value)
    assert "\n" not in line
    assert "USB latency timer is 16 ms, above the 4 ms that modules.arms.latency_timer assumes" in line
    assert f"(Permission denied); run 'echo 1 | sudo tee {timer}'" in line


def test_an_adapter_that_keeps_its_timer_names_the_setting_that_would_work(adapter, monkeypatch):
    port, sysfs, timer = adapter
    monkeypatch.setattr(usb_adapter, "_lower", lambda path: None)  # the write is accepted and ignored
    with pytest.raises(AdapterLatencyError, match="kept its USB latency timer at 16 ms.*modules.arms.latency_timer=16"):
        ensure_latency(port, 4.0, sysfs=sysfs)
