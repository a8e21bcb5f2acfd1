"""The DMD: a TI DLP LightCrafter 4500 (DLPC350 controller) that plays validation videos.

Modules, bottom up:

* ``protocol`` — 64-byte HID reports, messages, replies, multi-report reassembly, NACK;
* ``commands`` — typed DLPC350 commands (opcodes, payload encodings, reply decodings);
* ``rules`` / ``sequence`` — the device's timing and LUT rules; a checked pattern sequence;
* ``usb_transport`` — pyusb transport (find, detach usbhid, configure, timeouts, retries);
* ``controller`` — the command set as methods, with TI's waits and read-back polls;
* ``bitplanes`` / ``video`` — binary frames (drawn on the diamond mirror array by
  :mod:`angvel.instrument.optics.dmd_render`) packed into 24-bit video-port frames;
* ``base`` — the abstract DMD device: template methods, state machine, async upload, and
  device-neutral playback states, identity and diagnostics (what the rest of angvel uses);
* ``lightcrafter`` — the LightCrafter 4500 adapter, which decodes the DLPC350's registers;
* ``qt_video`` — the video port: frames shown on a pixel-exact display output (Qt);
* ``emulator`` / ``emulator_usb`` — the simulated DLPC350 and its pyusb backend;
* ``clock`` — real and manual time sources.

Importing this package imports nothing that needs pyusb; the USB modules do.
"""
