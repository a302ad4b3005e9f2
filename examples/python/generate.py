"""Generates the Python bindings of the sinsbench wire schema from the .proto files
(the single source of the schema) with protoc, as bundled by grpcio-tools.

    python generate.py            # writes gen/sinsbench/v1/*_pb2.py
"""
import pathlib
import sys

from grpc_tools import protoc

HERE = pathlib.Path(__file__).resolve().parent
PROTO_ROOT = HERE.parent.parent / "proto" / "proto"
OUT = HERE / "gen"


def main() -> int:
    files = sorted(str(p) for p in (PROTO_ROOT / "sinsbench" / "v1").glob("*.proto"))
    if not files:
        print(f"generate.py: no .proto files under {PROTO_ROOT}", file=sys.stderr)
        return 2
    OUT.mkdir(exist_ok=True)
    rc = protoc.main(["protoc", f"-I{PROTO_ROOT}", f"--python_out={OUT}", *files])
    if rc != 0:
        print(f"generate.py: protoc failed ({rc})", file=sys.stderr)
        return rc
    print(f"generate.py: {len(files)} files -> {OUT}/sinsbench/v1")
    return 0


if __name__ == "__main__":
    sys.exit(main())
