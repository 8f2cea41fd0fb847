"""One reader for OpenSim XML documents: models, setups, task sets, force sets, ExternalLoads.

Every OpenSim file this package reads goes through :func:`parse_file` (or
:func:`parse_string`), and every property through a :class:`Document` method that reads it the
way OpenSim's property of that type does. A value OpenSim would refuse, or read differently
from what it says, is a :class:`~histact.errors.HistactError` naming the file, the line and the
element path (``<Model name='m'>/<ForceSet>/<objects>/<Thelen2003Muscle name='a'>/<mass>``).

How OpenSim reads each kind of value (``OpenSim/Common/Property.h``, ``Object.cpp``;
SimTK ``String::tryConvertTo*``, ``readUnformatted``):

* **bool** (``Property<bool>``): after trimming and lower-casing, ``true`` or ``false``, else an
  integer that C++'s ``operator>>(bool&)`` accepts: ``0`` or ``1`` (``01``, ``+1``; a trailing
  non-digit ends the number). :meth:`Document.boolean`.
* **bool of a tool setup** (``PropertyBool``, the deprecated property class IK tasks, Scale
  setups, measurements and markers of tools still use): OpenSim reads true exactly when the
  lower-cased text is ``true`` and false otherwise, so ``1`` or ``yes`` silently mean false
  there. :meth:`Document.legacy_boolean` accepts ``true`` and ``false`` (and ``0``, which OpenSim
  also reads as false) and refuses the rest rather than reading them against their sense.
* **int**: an optionally signed decimal integer. **double**: a C-style number, or ``NaN``,
  ``Inf``, ``Infinity``, ``+Inf``, ``-Inf``, ``-Infinity`` in any case. **Vec3, Vec6, arrays**:
  whitespace-separated numbers (commas too, as some old files have), with a fixed count for
  ``Vec3``/``Vec6``.
* **sockets** (4.x): ``<socket_NAME>`` holding a component path; the 3.x spelling of the same
  connection is a plain property (``<body>``, ``<coordinate>``, ``<parent_body>``):
  :meth:`Document.socket` takes both.
* **object lists and sets**: ``<SetName><objects>…</objects><groups/></SetName>``; an object
  property may live in another file (``<IKTaskSet file="tasks.xml"/>``):
  :meth:`Document.referenced` follows it.

The parser keeps element names exactly as written: OpenSim 4 writes nested class names such as
``<HuntCrossleyForce::ContactParametersSet>``, which a namespace-aware XML parser (the standard
library's ElementTree) refuses as an unbound prefix.
"""

from __future__ import annotations

import copy
import math
import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Iterable
from pathlib import Path
from xml.parsers import expat

from histact.errors import HistactError

__all__ = [
    "REQUIRED",
    "Document",
    "apply_defaults",
    "parse_file",
    "parse_string",
]


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


#: The ``default`` of a read that must find its element.
REQUIRED = _Required()

_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")
_SPECIAL = {
    "nan": math.nan,
    "inf": math.inf,
    "infinity": math.inf,
    "+inf": math.inf,
    "+infinity": math.inf,
    "-inf": -math.inf,
    "-infinity": -math.inf,
}
_INTEGER = re.compile(r"[+-]?\d+")
_INTEGER_PREFIX = re.compile(r"[+-]?\d+")


def _parse(
    text: str | bytes, source: str, hollow: Iterable[str] = ()
) -> tuple[ET.Element, dict[int, int]]:
    """Build an ElementTree from ``text`` with a namespace-unaware expat parser (element names
    with ``:`` kept as written); also the line of every element. An element whose tag is in
    ``hollow`` is kept with its attributes but nothing inside it (what it holds is parsed,
    so the XML must still be well formed, but not built).

    The hollow elements that a scan of the bytes finds (:func:`_hollow_spans`) have their
    contents fed to expat with no handlers at all (it still parses them), checked: expat must
    report the element's start where the scan found its start tag and, as the next event
    after the contents, its end where the scan found its end tag. Where the scan was wrong,
    or the file is not well formed, the whole file is parsed again with every element's events
    handled, which gives the same tree and the same error messages."""
    hollow = frozenset(hollow)
    spans = _hollow_spans(text, hollow)
    if spans:
        try:
            return _build(text, source, hollow, spans)
        except (_ScanMissed, expat.ExpatError, LookupError, UnicodeError):
            pass  # parsed again below, as without the scan
    return _build(text, source, hollow, ())


class _ScanMissed(Exception):
    """Expat did not report a hollow element where the byte scan found its tags."""


def _build(text, source: str, hollow: frozenset[str], spans) -> tuple[ET.Element, dict[int, int]]:
    """:func:`_parse`'s tree and lines, the contents of the ``spans`` (:func:`_hollow_spans`)
    fed without handlers."""
    builder = ET.TreeBuilder()
    lines: dict[int, int] = {}
    parser = expat.ParserCreate()
    parser.buffer_text = True
    depth = 0  # inside a hollow element: how deep
    opened = -1  # the byte at which the next skipped hollow element starts
    closed = -1  # the byte at which the skipped element's end tag was found
    reached = False

    def start(tag, attributes):
        nonlocal depth, reached
        if closed >= 0:  # an element starts before the skipped one's end: not its end tag
            raise _ScanMissed
        element = builder.start(tag, attributes)
        lines[id(element)] = parser.CurrentLineNumber
        if tag in hollow:
            if parser.CurrentByteIndex == opened:  # its contents are fed without handlers
                reached = True
                return
            depth = 1  # its contents only counted, until its end
            parser.StartElementHandler, parser.EndElementHandler = inner_start, inner_end
            parser.CharacterDataHandler = None

    def inner_start(tag, attributes):
        nonlocal depth
        depth += 1

    def inner_end(tag):
        nonlocal depth
        depth -= 1
        if depth == 0:
            builder.end(tag)
            parser.StartElementHandler, parser.EndElementHandler = start, builder.end
            parser.CharacterDataHandler = builder.data

    def skipped_end(tag):
        nonlocal closed
        if parser.CurrentByteIndex != closed or tag not in hollow:
            raise _ScanMissed
        closed = -1
        builder.end(tag)
        parser.EndElementHandler = builder.end

    parser.StartElementHandler = start
    parser.EndElementHandler = builder.end
    parser.CharacterDataHandler = builder.data
    try:
        done = 0
        for tag_at, body, close in spans:
            opened, reached = tag_at, False
            parser.Parse(text[done:body], False)
            if not reached or closed >= 0:
                raise _ScanMissed
            parser.StartElementHandler = parser.EndElementHandler = None
            parser.CharacterDataHandler = None
            parser.Parse(text[body:close], False)
            closed = close
            parser.StartElementHandler, parser.EndElementHandler = start, skipped_end
            parser.CharacterDataHandler = builder.data
            done = close
        parser.Parse(text[done:] if spans else text, True)
        if closed >= 0:
            raise _ScanMissed
    except expat.ExpatError as error:
        if spans:
            raise
        raise HistactError(source, f"not a readable XML file ({error})") from None
    except (LookupError, UnicodeError) as error:  # an unknown or wrong encoding declaration
        if spans:
            raise
        raise HistactError(source, f"not a readable XML file (encoding: {error})") from None
    return builder.close(), lines


#: Encodings in which a byte scan for tags reads what expat reads (ASCII bytes are ASCII).
_SCANNED_ENCODINGS = {"utf-8", "utf8", "us-ascii", "ascii", "iso-8859-1", "latin-1", "latin1"}
_ENCODING = re.compile(rb"<\?xml[^>]*?encoding\s*=\s*[\"']([^\"']*)[\"']")
#: The rest of a start tag after its name: attributes, then ``>`` or ``/>`` (group 1).
_START_TAG_REST = re.compile(rb"""(?:\s+[^\s=/>]+\s*=\s*(?:"[^"]*"|'[^']*'))*\s*(/?)>""")


def _hollow_spans(text, hollow: frozenset[str]) -> list[tuple[int, int, int]]:
    """Where a scan of the file's bytes finds hollow elements: for each, where its start tag
    begins, where its contents begin (after the start tag) and where the first end tag of its
    name after that begins, in file order; only elements whose contents hold no start tag of
    the same name (there that end tag, if not in a comment or CDATA, is the element's own:
    :func:`_build` checks that expat agrees). None in a file with a DOCTYPE (entities) or in
    an encoding whose bytes are not ASCII's."""
    if not hollow or not isinstance(text, bytes):
        return []
    declared = _ENCODING.match(text)
    if declared and declared.group(1).decode("latin-1").lower() not in _SCANNED_ENCODINGS:
        return []
    found = []
    for name in hollow:
        opening = b"<" + name.encode("utf-8")
        closing = b"</" + opening[1:]
        at = text.find(opening)
        while at >= 0:
            rest = _START_TAG_REST.match(text, at + len(opening))
            following = text.find(opening, at + 1)
            if rest is not None and not rest.group(1):  # <Tag ...> (not <Tag/>, not <TagX)
                body = rest.end()
                close = text.find(closing, body)
                if close < 0:
                    break
                if not 0 <= following < close:  # no start tag of the name inside
                    found.append((at, body, close))
            at = following
    if not found:
        return []
    found.sort()
    if text.find(b"<!DOCTYPE", 0, found[0][0]) >= 0:  # entities: not scanned
        return []
    spans, done = [], 0
    for span in found:
        if span[0] >= done:  # not inside the one before
            spans.append(span)
            done = span[2]
    return spans


def parse_file(path: str | os.PathLike[str], *, hollow: Iterable[str] = ()) -> Document:
    """Parse an OpenSim XML file. A missing file raises :class:`FileNotFoundError`; a
    directory or malformed XML a :class:`HistactError` naming the file. The elements whose
    tags are in ``hollow`` are read empty (their attributes kept): what the reader will not
    look at (a model's muscles, for inverse kinematics) is not built."""
    path = Path(path)
    if path.is_dir():
        raise HistactError(path, "is a directory, not an XML file")
    data = path.read_bytes()
    root, lines = _parse(data, str(path), hollow)
    return Document(root, str(path), lines)


def parse_string(text: str, source: str = "<string>") -> Document:
    """Parse the text of an OpenSim XML document (``source`` names it in error messages)."""
    root, lines = _parse(text, source)
    return Document(root, source, lines)


def _describe(element: ET.Element) -> str:
    name = element.get("name")
    return f"<{element.tag} name={name!r}>" if name is not None else f"<{element.tag}>"


def _stripped(element: ET.Element | None) -> str | None:
    """The element's text without surrounding whitespace; None without an element."""
    if element is None:
        return None
    return (element.text or "").strip()


class Document:
    """A parsed OpenSim XML file: its root element, where it came from, and typed reads.

    ``source`` is the file (or the name given to a string); ``version`` the ``Version``
    attribute of an ``<OpenSimDocument>`` root (None for a bare root such as ``<ForceSet>``).
    Every read takes the element that holds the property and the property's tag;
    ``default=REQUIRED`` (the default) makes a missing property an error, any other default is
    returned when the element is missing or empty.
    """

    def __init__(self, root: ET.Element, source: str, lines: dict[int, int] | None = None):
        self.root = root
        self.source = source
        self._lines = lines or {}
        self._parents: dict[int, ET.Element] | None = None
        self.version: int | None = None
        if root.tag == "OpenSimDocument":
            written = root.get("Version", "").strip()
            if written:
                if not _INTEGER.fullmatch(written):
                    raise HistactError(
                        source, f"OpenSimDocument Version {written!r} is not a number"
                    )
                self.version = int(written)

    # -- where things are ----------------------------------------------------------------------
    def _parent_map(self) -> dict[int, ET.Element]:
        if self._parents is None:
            self._parents = {id(c): p for p in self.root.iter() for c in p}
        return self._parents

    def adopt(self, element: ET.Element, parent: ET.Element) -> None:
        """Record ``parent`` as the parent of ``element`` and its subtree (elements added to
        the tree after parsing), so that :meth:`where` can still name their path."""
        if self._parents is None:
            return  # built from the whole tree when first needed
        parents = self._parents
        parents[id(element)] = parent
        for inner in element.iter():
            for child in inner:
                parents[id(child)] = inner

    def where(self, element: ET.Element) -> str:
        """The element's path from the root, e.g. ``<Model name='m'>/<BodySet>/…``, with the
        line it starts on when it came from the file."""
        parents = self._parent_map()
        chain = [element]
        while id(chain[-1]) in parents:
            chain.append(parents[id(chain[-1])])
        chain.reverse()
        if len(chain) > 1 and chain[0].tag == "OpenSimDocument":
            chain = chain[1:]
        path = "/".join(_describe(e) for e in chain)
        line = self._lines.get(id(element))
        return f"line {line}: {path}" if line else path

    def error(self, element: ET.Element, message: str) -> HistactError:
        """A :class:`HistactError` naming the file and the element's path."""
        return HistactError(self.source, f"{self.where(element)}: {message}")

    def _bad(self, element: ET.Element, predicate: str) -> HistactError:
        """An error whose message is a predicate of the element (``<mass> 'x' is not …``)."""
        return HistactError(self.source, f"{self.where(element)} {predicate}")

    # -- elements ------------------------------------------------------------------------------
    @staticmethod
    def child(element: ET.Element | None, tag: str) -> ET.Element | None:
        """The first child element named ``tag`` (None when ``element`` is None)."""
        return None if element is None else element.find(tag)

    @staticmethod
    def objects(set_element: ET.Element | None) -> list[ET.Element]:
        """The objects of an OpenSim Set or object list (``<X><objects>…</objects></X>``)."""
        if set_element is None:
            return []
        holder = set_element.find("objects")
        return [] if holder is None else [e for e in holder if isinstance(e.tag, str)]

    def find_object(self, tag: str) -> ET.Element | None:
        """The root if it is a ``tag``, else its first descendant of that tag."""
        return self.root if self.root.tag == tag else self.root.find(f".//{tag}")

    def referenced(self, element: ET.Element | None) -> tuple[ET.Element | None, Document]:
        """An object property kept in another file (``<MeasurementSet file="m.xml"/>``): the
        element of the same tag in that file (relative to this one) and its document; the
        element itself and this document when it has no ``file`` attribute."""
        if element is None:
            return None, self
        external = (element.get("file") or "").strip()
        if not external or external == "Unassigned":
            return element, self
        other_path = Path(external)
        if not other_path.is_absolute():
            other_path = Path(self.source).parent / other_path
        other = parse_file(other_path)
        found = other.find_object(element.tag)
        if found is None:
            raise HistactError(other.source, f"holds no <{element.tag}> (named by {self.source})")
        return found, other

    # -- text ----------------------------------------------------------------------------------
    def _value(
        self, element: ET.Element, tag: str, default, what: str
    ) -> tuple[str | None, ET.Element]:
        child = element.find(tag)
        text = _stripped(child)
        if not text:
            if default is REQUIRED:
                if child is None:
                    raise self._bad(element, f"has no <{tag}> ({what})")
                raise self._bad(child, f"is empty ({what} expected)")
            return None, element if child is None else child
        return text, child

    def text(self, element: ET.Element, tag: str, default=REQUIRED) -> str:
        """A string property (``Property<std::string>``), without surrounding whitespace."""
        child = element.find(tag)
        if child is None:
            if default is REQUIRED:
                raise self._bad(element, f"has no <{tag}>")
            return default
        return _stripped(child) or ""

    def boolean(self, element: ET.Element, tag: str, default=REQUIRED) -> bool:
        """A ``Property<bool>``, read as SimTK's ``String::tryConvertToBool`` does."""
        text, child = self._value(element, tag, default, "true or false")
        if text is None:
            return default
        value = _to_bool(text)
        if value is None:
            raise self._bad(child, f"{text!r} is not true or false")
        return value

    def legacy_boolean(self, element: ET.Element, tag: str, default=REQUIRED) -> bool:
        """A deprecated ``PropertyBool`` (tool setups): ``true``/``false`` in any case, and ``0``
        (false, as OpenSim reads it). Anything else OpenSim silently reads as false, which is
        refused here rather than read against what it says."""
        text, child = self._value(element, tag, default, "true or false")
        if text is None:
            return default
        lowered = text.lower()
        if lowered == "true":
            return True
        if lowered in ("false", "0"):
            return False
        raise self._bad(
            child,
            f"{text!r} is not true or false (OpenSim reads anything but 'true' as false here)",
        )

    def integer(self, element: ET.Element, tag: str, default=REQUIRED) -> int:
        """A ``Property<int>``: an optionally signed decimal integer."""
        text, child = self._value(element, tag, default, "an integer")
        if text is None:
            return default
        if not _INTEGER.fullmatch(text):
            raise self._bad(child, f"{text!r} is not an integer")
        return int(text)

    def double(self, element: ET.Element, tag: str, default=REQUIRED) -> float:
        """A ``Property<double>``: a number, ``NaN`` or ``±Inf``/``±Infinity``."""
        text, child = self._value(element, tag, default, "a number")
        if text is None:
            return float(default)
        values = self._numbers(child, text)
        if len(values) != 1:
            raise self._bad(child, f"{text!r} is not one number")
        return values[0]

    def doubles(self, element: ET.Element, tag: str, count: int | None = None, default=REQUIRED):
        """A vector property (``Vec3``, ``Vec6``, ``Array<double>``) as a list of floats;
        ``count`` fixes its length."""
        text, child = self._value(element, tag, default, "numbers")
        if text is None:
            return [float(v) for v in default]
        values = self._numbers(child, text)
        if count is not None and len(values) != count:
            raise self._bad(child, f"has {len(values)} numbers, expected {count}")
        return values

    def strings(self, element: ET.Element, tag: str, default=()) -> list[str]:
        """A list of strings (``Property<std::string>`` list, ``Array<std::string>``)."""
        child = element.find(tag)
        if child is None:
            if default is REQUIRED:
                raise self._bad(element, f"has no <{tag}>")
            return list(default)
        return (_stripped(child) or "").split()

    def socket(self, element: ET.Element, name: str, old: Iterable[str] = (), default=REQUIRED):
        """The component path a 4.x ``<socket_NAME>`` holds, or the text of its 3.x spelling
        (``old``: e.g. ``("body",)`` for a marker's ``parent_frame``)."""
        for tag in (f"socket_{name}", *old):
            child = element.find(tag)
            if child is not None and _stripped(child):
                return _stripped(child)
        if default is REQUIRED:
            raise self._bad(element, f"has no <socket_{name}>")
        return default

    def _numbers(self, child: ET.Element, text: str) -> list[float]:
        if "," in text:
            text = text.replace(",", " ")
        tokens = text.split()
        # Fast path: Python's float() reads exactly the spellings _NUMBER accepts once the
        # text is ASCII without "_" (no Unicode digits, no digit separators) and every value
        # is finite (no nan/inf spellings, which OpenSim spells differently); anything else
        # goes token by token below.
        if text.isascii() and "_" not in text:
            try:
                values = [float(token) for token in tokens]
            except ValueError:
                pass
            else:
                total = sum(values)
                if total - total == 0.0:
                    return values
        values = []
        for token in tokens:
            value = _to_double(token)
            if value is None:
                raise self._bad(child, f"{token!r} is not a number")
            values.append(value)
        return values


def _to_bool(text: str) -> bool | None:
    lowered = text.strip().lower()
    if lowered == "true":
        return True
    if lowered == "false":
        return False
    # std::istream >> bool (no boolalpha): a long that must be 0 or 1.
    match = _INTEGER_PREFIX.match(lowered)
    if match is None:
        return None
    number = int(match.group())
    return {0: False, 1: True}.get(number)


def _to_double(token: str) -> float | None:
    lowered = token.lower()
    if lowered in _SPECIAL:
        return _SPECIAL[lowered]
    if not _NUMBER.fullmatch(token):
        return None
    return float(token)


# =============================================================================================
# <defaults>
# =============================================================================================


def apply_defaults(document: Document, container: ET.Element) -> list[str]:
    """Apply a ``<defaults>`` block of ``container`` (the model element) as OpenSim does.

    ``Object::updateDefaultObjectsFromXMLNode`` reads each object in ``<defaults>`` (the first
    of each class) and registers it as the default instance of its class; every object of that
    class read afterwards starts as a copy of it (``Object::newInstanceOfType``), so a property
    the object leaves out takes the value in ``<defaults>`` instead of the class's own default.
    Here each element of such a class gets a copy of every property element of the default that
    it lacks (by tag; by tag and name where the default holds several of a tag). Returns the
    classes that had a default.

    OpenSim's registration is process-wide: every file OpenSim reads later in the same process
    inherits those defaults too (a PointActuator without ``force_is_global`` read after
    Rajagopal2016.osim has it true). Here a document's defaults apply to that document only.
    """
    block = container.find("defaults")
    if block is None:
        return []
    defaults: dict[str, ET.Element] = {}
    for element in block:
        if isinstance(element.tag, str) and element.tag not in defaults:
            defaults[element.tag] = element
    container.remove(block)
    if not defaults:
        return []
    for element in list(container.iter()):
        default = defaults.get(element.tag)
        if default is None or element is default:
            continue
        _fill_from(document, element, default)
    return sorted(defaults)


def _fill_from(document: Document, element: ET.Element, default: ET.Element) -> None:
    tags = [child.tag for child in default]
    present_tags = {child.tag for child in element}
    present_named = {(child.tag, child.get("name")) for child in element}
    for child in default:
        if not isinstance(child.tag, str):
            continue
        if tags.count(child.tag) > 1:
            missing = (child.tag, child.get("name")) not in present_named
        else:
            missing = child.tag not in present_tags
        if missing:
            added = copy.deepcopy(child)
            element.append(added)
            document.adopt(added, element)
