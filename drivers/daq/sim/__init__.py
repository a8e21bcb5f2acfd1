"""Simulated DAQs: the device-side protocol core, a pty serial device and a pyusb backend."""
