"""The schema declaration, the committed .proto text and the MCAP schema data agree."""

import pytest
from google.protobuf import descriptor_pb2

from flutterwatch.service import schemas


def test_committed_proto_is_rendered_from_the_declaration():
    # the .proto in the repository is what the runtime descriptor says, byte for byte
    assert schemas.PROTO_PATH.read_text(encoding="utf-8") == schemas.render_proto(), (
        "service/schemas/flutterwatch_v1.proto is stale: run `python -m flutterwatch.service.schemas`"
    )


def test_file_descriptor_set_is_self_contained_and_names_every_message():
    fds = descriptor_pb2.FileDescriptorSet.FromString(schemas.file_descriptor_set())
    assert [f.name for f in fds.file] == [schemas.FILE_NAME]
    (f,) = fds.file
    assert f.package == "flutterwatch.v1" and f.syntax == "proto3"
    assert not f.dependency  # no imports: Foxglove and rerun need nothing else
    assert [m.name for m in f.message_type] == list(schemas.MESSAGE_NAMES)
    assert {e.name for e in f.enum_type} == {"WindowKind", "AlarmLevel"}


def test_field_numbers_are_unique_per_message():
    for d in schemas.DEFS:
        if isinstance(d, schemas.MessageDef):
            numbers = [f.number for f in d.fields]
            assert len(set(numbers)) == len(numbers), d.name
            assert d.name == "Mode" or d.fields[0].name == "schema_version"


def test_proto3_optional_field_has_presence():
    mode = schemas.message_class("Mode")()
    assert not mode.HasField("mac")
    mode.mac = 0.0  # an explicit zero is distinguishable from "no MAC"
    assert mode.HasField("mac")


def test_protoc_compiles_the_proto_to_the_same_descriptor(tmp_path):
    # runs where grpcio-tools is installed (not a project dependency; see docs/wire.md)
    protoc = pytest.importorskip("grpc_tools.protoc")
    out = tmp_path / "fds.bin"
    args = ["protoc", f"-I{schemas.PROTO_PATH.parent}", f"--descriptor_set_out={out}"]
    assert protoc.main([*args, str(schemas.PROTO_PATH)]) == 0
    (compiled,) = descriptor_pb2.FileDescriptorSet.FromString(out.read_bytes()).file
    assert compiled == schemas.file_descriptor_proto()
