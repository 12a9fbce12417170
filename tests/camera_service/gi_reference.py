"""Independent Aravis client (system python3 + gi, Aravis 0.8) used by the camera-service tests:
captures one software-triggered frame from a fake camera with given settings and writes the raw
pixels, so the test can learn what Aravis really delivers for a frame id (the reference pattern).

usage: /usr/bin/python3 gi_reference.py HOST PIXEL_FORMAT WIDTH HEIGHT EXPOSURE_US OUT_FILE
prints one JSON line: {"frame_id", "width", "height", "pixel_format", "bytes"}
"""

import json
import sys

import gi

gi.require_version("Aravis", "0.8")
from gi.repository import Aravis  # noqa: E402


def main() -> int:
    host, fmt, width, height, exposure, out = sys.argv[1:7]
    cam = Aravis.Camera.new(host)
    cam.set_string("TriggerMode", "Off")
    cam.set_string("PixelFormat", fmt)
    cam.set_integer("OffsetX", 0)
    cam.set_integer("OffsetY", 0)
    cam.set_integer("Width", int(width))
    cam.set_integer("Height", int(height))
    cam.set_float("ExposureTimeAbs", float(exposure))
    cam.set_integer("GevSCPSPacketSize", 1400)
    cam.set_string("TriggerSelector", "FrameStart")
    cam.set_string("TriggerMode", "On")
    cam.set_string("TriggerSource", "Software")
    cam.set_string("AcquisitionMode", "Continuous")
    # A plain UDP socket (not Aravis' packet ring, which takes in other traffic before its filter is
    # attached: docs/performance.md) with room for several frames.
    cam.gv_set_stream_options(Aravis.GvStreamOption.PACKET_SOCKET_DISABLED)
    stream = cam.create_stream(None, None)
    stream.set_property("socket-buffer", Aravis.GvStreamSocketBuffer.FIXED)
    stream.set_property("socket-buffer-size", 4 << 20)
    for _ in range(2):
        stream.push_buffer(Aravis.Buffer.new_allocate(cam.get_payload()))
    cam.start_acquisition()
    attempts = 10
    seen: list[str] = []  # what each failed attempt got, for the error message
    try:
        for _ in range(attempts):
            cam.software_trigger()
            buf = stream.timeout_pop_buffer(3_000_000)
            seen.append("timeout" if buf is None else buf.get_status().value_nick)
            if buf is not None and buf.get_status() == Aravis.BufferStatus.SUCCESS:
                data = bytes(buf.get_data())
                with open(out, "wb") as f:
                    f.write(data)
                print(
                    json.dumps(
                        {
                            "frame_id": buf.get_frame_id(),
                            "width": buf.get_image_width(),
                            "height": buf.get_image_height(),
                            "pixel_format": fmt,
                            "bytes": len(data),
                        }
                    )
                )
                return 0
            if buf is not None:
                stream.push_buffer(buf)
        print(f"no whole frame from {host} in {attempts} attempts: {', '.join(seen)}", file=sys.stderr)
        return 1
    finally:
        cam.stop_acquisition()


if __name__ == "__main__":
    sys.exit(main())
