"""The standard ROS 2 message definitions a run's MCAP file uses
(``docs/rig.md``, "ROS 2 bags"), written here because no ROS installation is
needed to write or read one: an MCAP file in the ``ros2`` profile carries
each topic's schema as the ``.msg`` text of its type followed by every type
it uses (the format ``ros2 bag record`` writes: blocks separated by a line of
80 ``=`` and headed ``MSG: package/Type``), and ``mcap-ros2-support`` encodes
and decodes CDR from that text alone.

The texts are those of ROS 2 Jazzy (the current long-term release's
``common_interfaces``, ``geometry2`` and ``rcl_interfaces``), so ``ros2 bag
play`` on Jazzy and later publishes them as they are. Every type but
``visualization_msgs/Marker`` is the same in Humble; Humble's Marker lacks
the texture and mesh-file fields, so there the marker topics do not play
(Foxglove decodes them from the schema on any distribution).
"""

from __future__ import annotations

SEPARATOR = "=" * 80

#: package/Type -> the type's own .msg text (constants and fields)
DEFINITIONS = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec\n",
    "builtin_interfaces/Duration": "int32 sec\nuint32 nanosec\n",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "std_msgs/String": "string data\n",
    "std_msgs/Float64": "float64 data\n",
    "std_msgs/ColorRGBA": "float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    "geometry_msgs/Pose": "Point position\nQuaternion orientation\n",
    "geometry_msgs/PointStamped": "std_msgs/Header header\nPoint point\n",
    "geometry_msgs/Transform": "Vector3 translation\nQuaternion rotation\n",
    "geometry_msgs/TransformStamped": "std_msgs/Header header\nstring child_frame_id\nTransform transform\n",
    "tf2_msgs/TFMessage": "geometry_msgs/TransformStamped[] transforms\n",
    "sensor_msgs/JointState": (
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n"
    ),
    "sensor_msgs/Image": (
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\n"
        "uint32 step\nuint8[] data\n"
    ),
    "sensor_msgs/CompressedImage": "std_msgs/Header header\nstring format\nuint8[] data\n",
    "diagnostic_msgs/KeyValue": "string key\nstring value\n",
    "diagnostic_msgs/DiagnosticStatus": (
        "byte OK=0\nbyte WARN=1\nbyte ERROR=2\nbyte STALE=3\nbyte level\nstring name\nstring message\n"
        "string hardware_id\nKeyValue[] values\n"
    ),
    "diagnostic_msgs/DiagnosticArray": "std_msgs/Header header\nDiagnosticStatus[] status\n",
    "rcl_interfaces/Log": (
        "byte DEBUG=10\nbyte INFO=20\nbyte WARN=30\nbyte ERROR=40\nbyte FATAL=50\n"
        "builtin_interfaces/Time stamp\nuint8 level\nstring name\nstring msg\nstring file\n"
        "string function\nuint32 line\n"
    ),
    "visualization_msgs/UVCoordinate": "float32 u\nfloat32 v\n",
    "visualization_msgs/MeshFile": "string filename\nuint8[] data\n",
    "visualization_msgs/Marker": (
        "int32 ARROW=0\nint32 CUBE=1\nint32 SPHERE=2\nint32 CYLINDER=3\nint32 LINE_STRIP=4\n"
        "int32 LINE_LIST=5\nint32 CUBE_LIST=6\nint32 SPHERE_LIST=7\nint32 POINTS=8\n"
        "int32 TEXT_VIEW_FACING=9\nint32 MESH_RESOURCE=10\nint32 TRIANGLE_LIST=11\n"
        "int32 ADD=0\nint32 MODIFY=0\nint32 DELETE=2\nint32 DELETEALL=3\n"
        "std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\n"
        "geometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\n"
        "builtin_interfaces/Duration lifetime\nbool frame_locked\ngeometry_msgs/Point[] points\n"
        "std_msgs/ColorRGBA[] colors\nstring texture_resource\nsensor_msgs/CompressedImage texture\n"
        "UVCoordinate[] uv_coordinates\nstring text\nstring mesh_resource\nMeshFile mesh_file\n"
        "bool mesh_use_embedded_materials\n"
    ),
    "visualization_msgs/MarkerArray": "Marker[] markers\n",
}

_PRIMITIVES = frozenset(
    "bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 string wstring".split()
)


def _field_types(package: str, text: str) -> list[str]:
    """The message types (package/Type) the fields of ``text`` use."""
    out = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        kind, rest = line.split(None, 1)
        if "=" in rest.split()[0]:
            continue  # a constant
        base = kind.split("[", 1)[0]
        if base in _PRIMITIVES:
            continue
        out.append(base if "/" in base else f"{package}/{base}")
    return out


def schema(name: str) -> tuple[str, str]:
    """(schema name ``package/msg/Type``, the concatenated definition) of
    ``name`` (``package/Type``), its dependencies depth first, each once."""
    if name not in DEFINITIONS:
        raise KeyError(f"no ROS 2 definition of {name}")
    seen, order = set(), []

    def visit(t: str) -> None:
        for dep in _field_types(t.split("/")[0], DEFINITIONS[t]):
            if dep not in seen:
                seen.add(dep)
                order.append(dep)
                visit(dep)

    visit(name)
    blocks = [DEFINITIONS[name].rstrip("\n")]
    blocks += [f"{SEPARATOR}\nMSG: {dep}\n{DEFINITIONS[dep].rstrip()}" for dep in order]
    package, type_name = name.split("/")
    return f"{package}/msg/{type_name}", "\n".join(blocks) + "\n"


def stamp(ns: int) -> dict:
    """``builtin_interfaces/Time`` of a time in nanoseconds."""
    ns = int(ns)
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def header(ns: int, frame_id: str = "") -> dict:
    return {"stamp": stamp(ns), "frame_id": frame_id}
