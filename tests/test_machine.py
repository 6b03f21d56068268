"""``machine.jsonl``'s ``code``: the commit of the checkout the library runs from, tried on real
git repositories holding a copy of ``autoserl/machine.py``."""

import importlib.util
import shutil
import subprocess
from pathlib import Path

MACHINE = Path(__file__).resolve().parents[1] / "autoserl" / "machine.py"


def _git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t",
                           *args], check=True, capture_output=True, text=True).stdout.strip()


def _source_commit(root: Path):
    """``source_commit()`` of a copy of the module at ``root/autoserl/machine.py``."""
    copy = root / "autoserl" / "machine.py"
    copy.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(MACHINE, copy)
    spec = importlib.util.spec_from_file_location(f"machine_copy_{abs(hash(root))}", copy)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.source_commit


def test_the_code_is_the_checkouts_commit_and_says_when_a_tracked_file_changed(tmp_path):
    repo = tmp_path / "repo"
    source_commit = _source_commit(repo)
    assert source_commit() is None  # not a git checkout yet: an installed copy
    _git(repo, "init", "-q")
    _git(repo, "add", "autoserl/machine.py")
    _git(repo, "commit", "-q", "-m", "one")
    head = _git(repo, "rev-parse", "--short=12", "HEAD")
    assert source_commit() == head
    (repo / "notes.txt").write_text("untracked files change no code that ran\n")
    assert source_commit() == head
    with open(repo / "autoserl" / "machine.py", "a") as f:
        f.write("# edited\n")
    assert source_commit() == head + "+dirty"
    _git(repo, "commit", "-q", "-am", "two")
    assert source_commit() == _git(repo, "rev-parse", "--short=12", "HEAD") != head


def test_a_copy_inside_another_repositorys_ignored_folder_names_no_commit(tmp_path):
    # a wheel installed into a virtual environment kept inside some project's checkout
    repo = tmp_path / "project"
    repo.mkdir()
    (repo / ".gitignore").write_text(".venv/\n")
    _git(repo, "init", "-q")
    _git(repo, "add", ".gitignore")
    _git(repo, "commit", "-q", "-m", "project")
    site = repo / ".venv" / "lib" / "site-packages"
    assert _source_commit(site)() is None
