"""A JSON Schema pattern matches the whole string in both languages: "cam0\\n" passes Python's `$` but not
ECMAScript's, so fgc_common.schemas matches patterns the ECMAScript way; here the C++ camera-service
(valijson, std::regex ECMAScript) is shown to refuse the very payload the Python validator refuses."""

from __future__ import annotations

import pytest

from fgc_common.schemas import InvalidMessage, store

pytestmark = pytest.mark.integration


@pytest.mark.timeout(90)
def test_a_label_with_a_trailing_newline_is_refused_by_python_and_by_the_camera_service(camera_rig):
    rig = camera_rig(["Mono8"], width=64, height=48, first=41)
    env = rig.trigger("nl-1", labels=["cam0\n"])
    with pytest.raises(InvalidMessage) as info:
        store().validate_event(env)
    assert info.value.code == "input.invalid_data"
    err = rig.probe.wait_type(
        "fgc.error.v1", where=lambda m: m.data["service"] == "camera_service" and "nl-1" in m.data.get("input", "")
    )
    assert err[0].data["code"].startswith("input.")
    rig.trigger("nl-2", labels=["cam0"])  # the same trigger without the newline is taken
    rig.wait_frames("nl-2", 1)
    assert not rig.frames("nl-1")
