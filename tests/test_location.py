"""The one location type: a local folder and an S3 prefix (a moto server on loopback) are
named, read, written, listed and pickled through the same calls, with the same results."""

from __future__ import annotations

import ast
import pickle
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import PROJECT_ROOT

from maniwav_data.errors import ConfigError
from maniwav_data.store.location import Location, parent_and_name

BUCKET = "maniwav-location"


def _fill(root: Location) -> None:
    root.write_bytes("a/one.json", b'{"n": 1}\n')
    (root / "a" / "two.json").write(b'{"n": 2}\n')
    (root / "a/notes.txt").write(b"text")
    root.write_json("b/doc.json", {"k": [1, 2]})


@pytest.fixture(scope="module")
def bucket() -> Iterator[str]:
    """A bucket of a moto S3 server on loopback, for this module's tests."""
    pytest.importorskip("s3fs")
    from _distributed import s3_server

    with s3_server():
        import fsspec

        fsspec.filesystem("s3").mkdir(BUCKET)
        yield BUCKET


@pytest.fixture(params=["local", "s3"])
def root(request: pytest.FixtureRequest, tmp_path: Path) -> Location:
    """An empty folder: here, or a prefix of its own in the bucket."""
    if request.param == "local":
        return Location(tmp_path / "ws")
    bucket = request.getfixturevalue("bucket")
    return Location(f"s3://{bucket}/{request.node.name.replace('[', '-').rstrip(']')}/ws")


def test_slash_gives_a_location_with_name_parent_and_suffix(root: Location) -> None:
    clip = root / "raw" / "GX010001.MP4"
    assert isinstance(clip, Location) and clip == root / "raw/GX010001.MP4"
    assert (clip.name, clip.stem, clip.suffix) == ("GX010001.MP4", "GX010001", ".MP4")
    assert clip.parent.parent == root and clip.remote == root.remote
    assert clip.relative_to(root) == "raw/GX010001.MP4"
    assert str(clip) == clip.url == f"{root.url}/raw/GX010001.MP4"
    with pytest.raises(ValueError, match="not below"):
        root.relative_to(clip)


def test_written_files_read_back_exist_and_list_alike(root: Location) -> None:
    _fill(root)
    assert root.read_bytes("a/one.json") == (root / "a/one.json").read_bytes() == b'{"n": 1}\n'
    assert (root / "b/doc.json").read_bytes() == b'{\n  "k": [\n    1,\n    2\n  ]\n}\n'
    with (root / "a/notes.txt").open() as fh:
        assert fh.read() == b"text"
    assert root.exists("a/two.json") and (root / "a/two.json").is_file()
    assert (root / "a").exists() and not (root / "a").is_file()
    assert not root.exists("a/three.json") and not (root / "a/three.json").is_file()
    found = root.glob("a/*.json")
    assert [p.relative_to(root) for p in found] == ["a/one.json", "a/two.json"]
    assert all(isinstance(p, Location) and p.remote == root.remote for p in found)
    assert (root / "a/two.json").info()["type"] == "file"  # type: ignore[index]
    assert (root / "a").info()["type"] == "directory"  # type: ignore[index]
    assert (root / "nothing").info() is None
    with pytest.raises(FileNotFoundError):
        (root / "a/three.json").read_bytes()


def test_an_output_appears_only_when_its_block_ends_without_error(root: Location) -> None:
    with pytest.raises(RuntimeError), root.output("built.txt") as tmp:
        tmp.write_text("half")
        raise RuntimeError("interrupted")
    assert not root.exists("built.txt")
    with root.output("built.txt") as tmp:
        tmp.write_text("whole")
    assert root.read_bytes("built.txt") == b"whole"
    root.remove("built.txt")
    assert not root.exists("built.txt")


def test_a_location_pickles_as_its_url_and_works_where_it_lands(root: Location) -> None:
    _fill(root)
    back = pickle.loads(pickle.dumps(root / "a"))
    assert back == root / "a" and "_fs" not in vars(back)
    assert back.read_bytes("one.json") == b'{"n": 1}\n'
    assert len(pickle.dumps(root)) < 200  # the URL, not a filesystem object


def test_of_keeps_a_location_and_converts_a_caller_s_path_once(tmp_path: Path) -> None:
    loc = Location(tmp_path)
    assert Location.of(loc) is loc
    assert Location.of(str(tmp_path)) == Location.of(tmp_path) == loc
    assert Location.of(f"file://{tmp_path}") == loc and not loc.remote
    assert loc.local == tmp_path and loc.path == tmp_path
    remote = Location.of("s3://bucket/ws/")
    assert remote.remote and remote.url == "s3://bucket/ws" and remote.path == "s3://bucket/ws"
    assert (remote / "a/../b.json").url == "s3://bucket/ws/b.json"  # folded as a key
    assert remote.parent == Location("s3://bucket") and remote.parent.parent == remote.parent
    with pytest.raises(ConfigError, match="local path"):
        _ = remote.local


def test_parent_and_name_splits_a_file_and_refuses_a_bare_bucket(tmp_path: Path) -> None:
    assert parent_and_name(tmp_path / "x.json") == (Location(tmp_path), "x.json")
    assert parent_and_name(Location("s3://b/k/x.json")) == (Location("s3://b/k"), "x.json")
    with pytest.raises(ConfigError, match="not the bucket"):
        parent_and_name("s3://bucket")


def test_only_the_location_modules_tell_a_url_from_a_path() -> None:
    """Stages and the CLI ask a Location; they never call ``is_url`` themselves."""
    allowed = {"maniwav_data/store/location.py", "maniwav_data/store/remote.py"}
    callers = []
    for path in sorted(
        [*(PROJECT_ROOT / "maniwav_data").rglob("*.py"), *(PROJECT_ROOT / "cli").rglob("*.py")]
    ):
        rel = path.relative_to(PROJECT_ROOT).as_posix()
        for node in ast.walk(ast.parse(path.read_text(), rel)):
            named = node.id if isinstance(node, ast.Name) else getattr(node, "attr", None)
            if named == "is_url" and rel not in allowed:
                callers.append(f"{rel}:{node.lineno}")  # type: ignore[attr-defined]
    assert callers == []


def test_many_files_a_sibling_and_a_local_copy_alike(root: Location) -> None:
    root.write_many({"m/a.bin": b"a", "m/b.bin": b"bb"})
    assert root.read_many(["m/b.bin", "m/a.bin"]) == [b"bb", b"a"]
    assert root.read_many([]) == []
    folder = root / "m"
    assert folder.with_name("m.shards") == root / "m.shards"
    assert folder.replacing == root / "m.replacing"
    with folder.as_local() as local:
        assert sorted(p.name for p in local.iterdir()) == ["a.bin", "b.bin"]
        assert (local / "b.bin").read_bytes() == b"bb"
    with (root / "built").output(commit_keys=("x.txt",)) as tmp:  # no rel: the location itself
        tmp.mkdir()
        (tmp / "x.txt").write_text("x")
    assert (root / "built").read_bytes("x.txt") == b"x"
    (root / "built").remove()
    assert not root.exists("built/x.txt")
    assert (root / "m").resolved() == root / "m"


def test_a_folder_is_published_whole_on_object_storage_only(root: Location) -> None:
    target = root / "ds"
    if not target.remote:
        with pytest.raises(ConfigError, match="object storage"), target.publishing(("k.json",)):
            pass
        return
    with target.publishing(("k.json",)) as first:
        assert first == target  # nothing there yet: written in place
        first.write_bytes("body.bin", b"1")
        first.write_bytes("k.json", b"{}")
    with target.publishing(("k.json",)) as second:
        assert second == target.replacing  # the old one stays readable meanwhile
        assert target.read_bytes("body.bin") == b"1"
        second.write_bytes("body.bin", b"2")
        second.write_bytes("k.json", b"{}")
    assert target.read_bytes("body.bin") == b"2" and not target.replacing.exists()


def test_stages_import_nothing_from_the_fsspec_module() -> None:
    """Outside store/, places are read and written through Location, never through the
    free functions of ``store/remote.py``."""
    importers = []
    for path in sorted(
        [*(PROJECT_ROOT / "maniwav_data").rglob("*.py"), *(PROJECT_ROOT / "cli").rglob("*.py")]
    ):
        rel = path.relative_to(PROJECT_ROOT).as_posix()
        if rel.startswith("maniwav_data/store/"):
            continue
        for node in ast.walk(ast.parse(path.read_text(), rel)):
            if isinstance(node, ast.ImportFrom) and (node.module or "").endswith("store.remote"):
                importers.append(f"{rel}:{node.lineno}")
            if isinstance(node, ast.ImportFrom) and any(a.name == "remote" for a in node.names):
                importers.append(f"{rel}:{node.lineno}")
    assert importers == []
