#!/usr/bin/env python3
"""Writes tests/fixtures/ros2/<name>.cdr: each message of samples.json encoded by
mcap-ros2-support (Foxglove's ROS 2 encoder for Python) under the ros2msg definition
tracksight records (<datatype>.msg beside it, kept equal to the server's by a unit test).
The server's unit tests encode the same messages and must produce these bytes.

    python3 -m pip install mcap-ros2-support
    python3 tests/peers/ros2/make_fixtures.py
"""
import json
import pathlib

from mcap_ros2._dynamic import serialize_dynamic

HERE = pathlib.Path(__file__).resolve().parents[2] / "fixtures" / "ros2"


def main():
    samples = json.loads((HERE / "samples.json").read_text())
    for name, sample in samples.items():
        datatype = sample["datatype"]
        text = (HERE / (datatype.replace("/", "_") + ".msg")).read_text()
        encode = serialize_dynamic(datatype, text)[datatype]
        data = encode(sample["message"])
        (HERE / f"{name}.cdr").write_bytes(data)
        print(f"{name}: {datatype}, {len(data)} bytes")


if __name__ == "__main__":
    main()
