"""A rendered scene as Mitsuba 3 scene files: XML, PLY meshes, EXR textures.

Mitsuba (3.9) has no Python writer of its XML format, so this module writes it
from the dictionary that :func:`fslab.render.mitsuba_scene.build_scene` hands
to ``mitsuba.load_dict`` (:func:`~fslab.render.mitsuba_scene.scene_dict`), one
entry for one element, so that ``mitsuba.load_file`` of the XML gives the same
scene:

- a nested dictionary is a plugin, its tag (``shape``, ``bsdf``, ``emitter``,
  ``texture``, ``sensor``, ``film``, ``rfilter``, ``sampler``, ``integrator``)
  read from its ``type`` (:data:`PLUGIN_TAGS`); a plain value at the top is a
  property of the scene (``embree_use_robust_intersections``);
- ``bool``, ``int``, ``float`` and ``str`` values are ``<boolean>``,
  ``<integer>``, ``<float>`` and ``<string>`` properties (floats written with
  the shortest decimal that reads back to the same double);
- a transform (``to_world``) is ``<transform><matrix value="16 numbers"/>``,
  row by row, the float32 matrix that Mitsuba holds;
- each mesh (:class:`~fslab.render.mitsuba_scene.MeshShape`) is a
  ``<shape type="ply">`` with its BSDF, its arrays in a binary PLY file
  (float32 positions and vertex normals, as in the rendered mesh);
- the pattern's radiance bitmap is an OpenEXR file (one float32 channel ``Y``)
  read by a ``bitmap`` texture with ``raw`` set, as rendered.

What renders the run's image from the XML is in its comment
(``fslab.render.image_scenes``): in physical mode ``mitsuba.render``; in geometric mode
fslab's tracer, and stock Mitsuba's ``mitsuba.render`` to within sampling noise
and Fresnel loss, because the radiance under a solid is written n^2 times the
pattern's, as physical mode renders it (Mitsuba's dielectric divides radiance by
n^2 where a ray leaves the solid), and the sampler is ``multijitter``; the
comment then names the texture fslab's tracer saw (``docs/run-directory.md``).

The one thing that does not load back bit for bit: Mitsuba's PLY loader
normalises the vertex normals again in float32, which moves some of a curved
surface's by one unit in the last place, and a render through it by about
1e-5 of full scale (flat surfaces, and everything without a mesh, render
identically).

:func:`scene_xml` is the pure part (plain values in, text out);
:class:`SceneExport` writes the files of a run's scenes through a callback,
each mesh and texture once however many scenes share it. The layout inside
the run directory's ``scene/`` folder is in ``docs/run-directory.md``.
"""

from __future__ import annotations

import hashlib
import xml.etree.ElementTree as ET
from collections.abc import Callable, Mapping
from functools import partial
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fslab.render.backend import mitsuba
from fslab.render.mesh import MeshPart
from fslab.render.mitsuba_scene import MeshShape

__all__ = ["PLUGIN_TAGS", "SCENE_XML_VERSION", "SceneExport", "ply_bytes", "scene_xml"]

#: The ``version`` attribute of ``<scene>``: Mitsuba 3's XML format.
SCENE_XML_VERSION = "3.0.0"

#: XML tag of each plugin type the scene dictionaries use (a plugin of another
#: type is refused by :func:`scene_xml`, so a new one cannot be written wrongly).
PLUGIN_TAGS: Mapping[str, str] = {
    "rectangle": "shape",
    "ply": "shape",
    "area": "emitter",
    "bitmap": "texture",
    "uniform": "texture",
    "diffuse": "bsdf",
    "dielectric": "bsdf",
    "perspective": "sensor",
    "thinlens": "sensor",
    "hdrfilm": "film",
    "box": "rfilter",
    "independent": "sampler",
    "multijitter": "sampler",
    "path": "integrator",
}

#: Write one file of the export: (path relative to the export folder, with "/"; content).
WriteFile = Callable[[str, bytes], None]


def _number(value: float | np.floating[Any]) -> str:
    """The shortest decimal that reads back to the same double."""
    return repr(float(value))


def _property(parent: ET.Element, name: str, value: Any, where: str) -> None:
    """Append the element of one dictionary entry ``name: value`` to ``parent``."""
    if isinstance(value, Mapping):
        _plugin(parent, value, where, name=name)
    elif isinstance(value, (bool, np.bool_)):
        ET.SubElement(parent, "boolean", name=name, value="true" if value else "false")
    elif isinstance(value, (int, np.integer)):
        ET.SubElement(parent, "integer", name=name, value=str(int(value)))
    elif isinstance(value, (float, np.floating)):
        ET.SubElement(parent, "float", name=name, value=_number(value))
    elif isinstance(value, str):
        ET.SubElement(parent, "string", name=name, value=value)
    elif isinstance(value, np.ndarray) and value.shape == (4, 4):
        transform = ET.SubElement(parent, "transform", name=name)
        ET.SubElement(transform, "matrix", value=" ".join(_number(v) for v in value.ravel()))
    else:
        raise ValueError(f"scene entry {where}: a {type(value).__name__} has no Mitsuba XML "
                         "form here (allowed: plugin dict, bool, int, float, str, 4x4 matrix)")


def _plugin(parent: ET.Element, desc: Mapping[str, Any], where: str, *, name: str) -> None:
    kind = desc.get("type")
    if not isinstance(kind, str) or kind not in PLUGIN_TAGS:
        raise ValueError(f"scene entry {where}: plugin type {kind!r} is not one this export "
                         f"writes ({', '.join(sorted(PLUGIN_TAGS))})")
    # top-level objects are named by id (as load_dict does with their keys), nested ones
    # by the property name their parent looks them up by
    element = ET.SubElement(parent, PLUGIN_TAGS[kind],
                            {"type": kind, "id" if parent.tag == "scene" else "name": name})
    for key, value in desc.items():
        if key != "type":
            _property(element, key, value, f"{where}.{key}")


def scene_xml(desc: Mapping[str, Any], *, comment: str | None = None) -> str:
    """Mitsuba 3 XML text of a scene dictionary of plain values.

    Parameters
    ----------
    desc : mapping
        A ``mitsuba.load_dict`` scene dictionary (``"type": "scene"``) whose
        values are plugin dictionaries (types in :data:`PLUGIN_TAGS`),
        ``bool``, ``int``, ``float``, ``str`` or a (4, 4) array (a transform
        matrix): files are named by ``filename`` strings.
    comment : str, optional
        Written as an XML comment before ``<scene>`` (``--`` is not allowed in it).

    Returns
    -------
    str
        The XML document, UTF-8 declared, indented by two spaces.

    Raises
    ------
    ValueError
        A value or plugin type without an XML form here, naming its entry.

    Examples
    --------
    >>> print(scene_xml({"type": "scene", "integrator": {"type": "path", "max_depth": 8}}))
    <?xml version="1.0" encoding="utf-8"?>
    <scene version="3.0.0">
      <integrator type="path" id="integrator">
        <integer name="max_depth" value="8" />
      </integrator>
    </scene>
    <BLANKLINE>
    """
    if desc.get("type") != "scene":
        raise ValueError(f"scene entry type={desc.get('type')!r}: must be 'scene'")
    if comment is not None and "--" in comment:
        raise ValueError("an XML comment cannot hold '--'")
    root = ET.Element("scene", version=SCENE_XML_VERSION)
    for key, value in desc.items():
        if key == "type":
            continue
        if isinstance(value, Mapping):
            _plugin(root, value, key, name=key)
        else:  # a property of the scene itself (Embree's robust traversal)
            _property(root, key, value, key)
    ET.indent(root, space="  ")
    head = '<?xml version="1.0" encoding="utf-8"?>\n'
    if comment is not None:
        head += "<!--\n" + comment.rstrip("\n") + "\n-->\n"
    return head + ET.tostring(root, encoding="unicode") + "\n"


def ply_bytes(part: MeshPart) -> bytes:
    """Binary PLY of a mesh: float32 positions and vertex normals, int32 faces.

    The float32 values are those the rendered ``mitsuba.Mesh`` holds (the
    float64 arrays rounded to nearest), the faces in their order and winding.
    """
    import trimesh
    from trimesh.exchange.ply import export_ply

    mesh = trimesh.Trimesh(
        vertices=part.vertices_mm.astype(np.float32), faces=part.faces,
        vertex_normals=part.normals.astype(np.float32), process=False, validate=False,
    )
    return bytes(export_ply(mesh, encoding="binary", vertex_normal=True,
                            include_attributes=False))


def _exr_bytes(bitmap: Any) -> bytes:
    """An OpenEXR file of a Mitsuba bitmap, written by Mitsuba (what its loader reads)."""
    mi = mitsuba()
    stream = mi.MemoryStream()
    bitmap.write(stream, mi.Bitmap.FileFormat.OpenEXR)
    return bytes(stream.raw_buffer())


def _digest(*arrays: NDArray[Any]) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


class SceneExport:
    """Write scenes as Mitsuba XML files, their meshes and textures as files beside them.

    A scene added as ``add(folder, name, desc)`` is ``<folder>/<name>.xml``;
    its meshes are ``meshes/<name>/<key>.ply`` and its bitmaps
    ``textures/<name>/<key>.exr`` (``key``: the scene entry holding it), each
    written once: a later scene with the same arrays refers to the file of the
    first.

    Parameters
    ----------
    write : callable
        ``write(path, data)`` stores one file, ``path`` relative to the export
        folder with ``/`` separators (:meth:`fslab.rundir.RunWriter.scene_file`).

    Attributes
    ----------
    files : list of str
        Every path written, in order.
    """

    def __init__(self, write: WriteFile) -> None:
        self._write = write
        self._by_digest: dict[str, str] = {}  # content digest -> path written
        self.files: list[str] = []

    def _store(self, path: str, data: bytes) -> None:
        if path in self.files:
            raise ValueError(f"scene export: {path} written twice (two scenes of one name "
                             "with different contents)")
        self._write(path, data)
        self.files.append(path)

    def _asset(self, digest: str, path: str, data: Callable[[], bytes]) -> str:
        if digest not in self._by_digest:
            self._store(path, data())
            self._by_digest[digest] = path
        return "../" + self._by_digest[digest]

    def _convert(self, value: Any, name: str, key: str) -> Any:
        mi = mitsuba()
        if isinstance(value, MeshShape):
            part = value.part
            return {
                "type": "ply",
                "filename": self._asset(
                    "ply:" + _digest(part.vertices_mm, part.faces, part.normals),
                    f"meshes/{name}/{key}.ply", lambda: ply_bytes(part)),
                "bsdf": self._convert(value.bsdf, name, key),
            }
        if isinstance(value, Mapping):
            out: dict[str, Any] = {}
            for k, v in value.items():
                if isinstance(v, mi.Bitmap):
                    out["filename"] = self._asset(
                        "exr:" + _digest(np.asarray(v)),
                        f"textures/{name}/{key}.exr", partial(_exr_bytes, v))
                else:
                    out[k] = self._convert(v, name, key)
            return out
        if isinstance(value, mi.ScalarTransform4f):
            return np.array(value.matrix, dtype=np.float64)
        return value

    def plain(self, name: str, desc: Mapping[str, Any]) -> dict[str, Any]:
        """``desc`` in plain values, its meshes and bitmaps written as files.

        Parameters
        ----------
        name : str
            The scene's name, which names its files (see the class).
        desc : mapping
            A :func:`fslab.render.mitsuba_scene.scene_dict` dictionary.

        Returns
        -------
        dict
            The dictionary :func:`scene_xml` writes: each mesh a ``ply`` shape
            and each ``bitmap`` a ``filename`` (relative to ``<folder>/``), each
            transform its 4 x 4 matrix. Plain dictionaries pass unchanged.
        """
        return {k: v if k == "type" else self._convert(v, name, k) for k, v in desc.items()}

    def add(self, folder: str, name: str, desc: Mapping[str, Any], *,
            comment: str | None = None) -> str:
        """Write the scene ``desc`` as ``<folder>/<name>.xml`` with the files it needs.

        Parameters
        ----------
        folder, name : str
            Where the XML goes (one folder deep: it refers to files as ``../``).
        desc : mapping
            A :func:`fslab.render.mitsuba_scene.scene_dict` dictionary or its
            :meth:`plain` form, with ``sensor`` and ``integrator`` entries when
            ``mitsuba.render`` is to render it as it is.
        comment : str, optional
            How the scene was used, written at the top of the XML.

        Returns
        -------
        str
            The XML's path.
        """
        path = f"{folder}/{name}.xml"
        self._store(path, scene_xml(self.plain(name, desc), comment=comment).encode("utf-8"))
        return path
