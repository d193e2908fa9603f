"""Reliability of the solver cache (issue 11) and the one-controller-two-threads guard.

The rule: no cache state crashes the process or fails forever.  A damaged
entry is rebuilt, or refused with a ``SolverBuildError`` that names the
directory to delete.  Everything that could crash (loading a damaged library,
two threads in one controller) runs in a subprocess, so that a SIGBUS/SIGSEGV
fails the test instead of killing pytest.

One solver (quad_x, P = 0, N = 5) is built once per session; each test works
on its own copy of that cache (``PNMPC_CACHE_DIR`` of the subprocess).
"""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import stat
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from pnmpc import _build_store, _solver_cache, _stepper
from pnmpc.errors import SolverBuildError

# Prints one JSON line about the controller it builds (or the typed error it gets).
RUNNER = textwrap.dedent(
    """
    import json, os, sys
    import numpy as np
    import pnmpc

    try:
        c = pnmpc.NMPC(pnmpc.Platform.preset("quad_x"), n_features=0, horizon_steps=5)
    except pnmpc.PnmpcError as exc:
        print(json.dumps({"error": type(exc).__name__, "message": str(exc)}))
        sys.exit(0)
    x = np.zeros(c.layout.nx); x[2] = 1.0; x[12:16] = c.platform.hover_thrusts()
    r = c.step(x, c.hover_reference(), np.zeros((c.N + 1, 0, 6)))
    with open("/proc/self/maps") as f:
        mapped = sorted({line.split()[-1] for line in f
                         if "libacados_ocp_solver_" in line or "_pnmpc_stepper" in line})
    print(json.dumps({"built_now": c.cache_entry.built_now, "binding": c.step_binding.name,
                      "status": r.status.name, "lib": c.acados_solver.shared_lib_name,
                      "directory": str(c.cache_entry.directory), "model": c.model_name, "mapped": mapped}))
    """
)


def run_python(cache: Path, code: str, timeout: float = 600) -> dict:
    """Run ``code`` with ``PNMPC_CACHE_DIR=cache``; it must exit 0; returns its last line as JSON."""
    env = {**os.environ, "PNMPC_CACHE_DIR": str(cache)}
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, (
        f"exit {proc.returncode} ({'killed by signal ' + str(-proc.returncode) if proc.returncode < 0 else 'error'})\n"
        f"{proc.stderr[-4000:]}"
    )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def run_controller(cache: Path, prelude: str = "") -> dict:
    return run_python(cache, prelude + RUNNER)


@pytest.fixture(scope="session")
def pristine(tmp_path_factory) -> Path:
    """A cache with the test solver and the step binding, built once under umask 022."""
    cache = tmp_path_factory.mktemp("pristine-cache")
    out = run_controller(cache, "import os; os.umask(0o022)\n")
    assert out["built_now"] is True and out["status"] == "SUCCESS" and out["binding"] == "EXTENSION"
    return cache


class Cache:
    """A private copy of the pristine cache."""

    def __init__(self, root: Path):
        self.root = root
        self.solver = next(p for p in (root / "solvers").iterdir() if p.is_dir())
        self.stepper = next(p for p in (root / "stepper").iterdir() if p.is_dir())
        self.library = next(self.solver.glob("libacados_ocp_solver_*.so"))
        self.extension = next(self.stepper.glob("_pnmpc_stepper*.so"))
        self.model = self.library.name[len("libacados_ocp_solver_") : -len(".so")]

    def solver_ok(self) -> bool:
        return _build_store.verify_entry(self.solver, _solver_cache.solver_files(self.model))[0] is not None

    def stepper_ok(self) -> bool:
        return _build_store.verify_entry(self.stepper, (self.extension.name,))[0] is not None


@pytest.fixture
def cache(pristine, tmp_path) -> Cache:
    root = tmp_path / "cache"
    shutil.copytree(pristine, root, symlinks=True)
    return Cache(root)


def _overwrite_middle(path: Path) -> None:
    size = path.stat().st_size
    with open(path, "r+b") as f:
        f.seek(size // 2)
        f.write(b"\xcc" * 4096)


SOLVER_DAMAGE = {
    "truncated_library": lambda c: os.truncate(c.library, c.library.stat().st_size // 2),
    "overwritten_library": lambda c: _overwrite_middle(c.library),
    "deleted_ocp_json": lambda c: (c.solver / "ocp.json").unlink(),
    "garbled_ocp_json": lambda c: (c.solver / "ocp.json").write_bytes(b"\xff\xfe{not json\x00"),
    "entry_is_a_file": lambda c: (shutil.rmtree(c.solver), c.solver.write_text("not a cache entry")),
}


@pytest.mark.parametrize("damage", sorted(SOLVER_DAMAGE))
def test_a_damaged_solver_entry_is_rebuilt(cache, damage):
    killed = cache.root / "solvers" / f"{cache.solver.name}.tmp-killedbuild"  # left by a SIGKILLed build
    killed.mkdir()
    (killed / "half-written.c").write_text("int")
    SOLVER_DAMAGE[damage](cache)
    assert not cache.solver_ok()
    out = run_controller(cache.root)
    assert out["built_now"] is True and out["status"] == "SUCCESS"
    assert out["directory"] == str(cache.solver) and cache.solver_ok()
    assert not killed.exists() and not list((cache.root / "solvers").glob("*.tmp-*"))
    # The next construction loads the repaired entry as it is.
    again = run_controller(cache.root)
    assert again["built_now"] is False and again["status"] == "SUCCESS"


def test_a_damaged_entry_that_cannot_be_rebuilt_names_the_folder_to_delete(cache):
    os.truncate(cache.library, 4096)
    prelude = textwrap.dedent(
        """
        import shutil
        real_which = shutil.which
        shutil.which = lambda tool, *a, **k: None if tool == "gcc" else real_which(tool, *a, **k)
        """
    )
    out = run_controller(cache.root, prelude)
    assert out["error"] == "SolverBuildError"
    message = out["message"]
    assert f"the cached build {cache.solver} is damaged" in message
    assert "libacados_ocp_solver_" in message and "has 4096 bytes" in message
    assert f"delete {cache.solver}" in message and "needs gcc on PATH" in message


@pytest.mark.parametrize("damage", ["truncated", "deleted", "overwritten"])
def test_a_damaged_step_binding_is_rebuilt(cache, damage):
    {
        "truncated": lambda: os.truncate(cache.extension, 5000),
        "deleted": lambda: cache.extension.unlink(),
        "overwritten": lambda: _overwrite_middle(cache.extension),
    }[damage]()
    out = run_controller(cache.root)
    assert out["binding"] == "EXTENSION" and out["status"] == "SUCCESS" and out["built_now"] is False
    assert cache.stepper_ok()
    assert any(str(cache.stepper) in m for m in out["mapped"])


def test_a_step_binding_that_verifies_but_does_not_import_is_rebuilt_once(cache):
    # Garbage that matches its manifest: only the import can tell.
    cache.extension.write_bytes(b"\x7fELF not really" * 100)
    manifest = json.loads((cache.stepper / "pnmpc-build.json").read_text())
    digest, size = _build_store._file_digest(cache.extension)
    manifest["files"][cache.extension.name] = {"sha256": digest, "size": size}
    (cache.stepper / "pnmpc-build.json").write_text(json.dumps(manifest))
    assert cache.stepper_ok()
    out = run_controller(cache.root)
    assert out["binding"] == "EXTENSION" and out["status"] == "SUCCESS"
    assert _build_store.entry_id(cache.stepper) != manifest["id"]  # rebuilt


def test_a_step_binding_that_never_imports_is_a_typed_error(cache, monkeypatch):
    """No ImportError escapes: after one rebuild the binding is refused (the controller then uses ctypes)."""
    monkeypatch.setenv("PNMPC_CACHE_DIR", str(cache.root))
    imports = []

    def broken_import(path):
        imports.append(path)
        raise ImportError(f"{path}: undefined symbol: PyFoo")

    monkeypatch.setattr(_stepper, "_import", broken_import)
    before = _build_store.entry_id(cache.stepper)
    with pytest.raises(
        _stepper.StepperUnavailable, match=rf"does not import .*undefined symbol.*; delete {cache.stepper}"
    ):
        _stepper.load_stepper_module.__wrapped__()
    assert len(imports) == 2 and _build_store.entry_id(cache.stepper) != before


def test_a_moved_cache_loads_from_its_own_directory(tmp_path):
    original, moved = tmp_path / "original", tmp_path / "moved"
    built = run_controller(original)
    assert built["built_now"] is True
    shutil.copytree(original, moved, symlinks=True)
    shutil.rmtree(original)
    out = run_controller(moved)
    assert out["built_now"] is False and out["status"] == "SUCCESS"
    entry = moved / "solvers" / Path(built["directory"]).name
    assert out["lib"] == str(entry / f"libacados_ocp_solver_{out['model']}.so")
    assert out["mapped"] and all(m.startswith(str(moved)) for m in out["mapped"])
    # ocp.json still names the original build directory: the override did it.
    assert json.loads((entry / "ocp.json").read_text())["code_export_directory"].startswith(str(original))


def test_a_copied_cache_does_not_load_the_original(cache, pristine):
    out = run_controller(cache.root)
    assert out["built_now"] is False
    assert out["mapped"] and all(m.startswith(str(cache.root)) for m in out["mapped"])
    assert not any(m.startswith(str(pristine)) for m in out["mapped"])


def test_built_entries_follow_the_umask(pristine):
    """The pristine cache was built under umask 022: everything is group/other readable."""
    entries = [p for sub in ("solvers", "stepper") for p in (pristine / sub).iterdir() if p.is_dir()]
    assert len(entries) == 2
    for entry in entries:
        for path in [entry, *entry.rglob("*")]:
            mode = stat.S_IMODE(path.lstat().st_mode)
            if path.is_dir() or mode & stat.S_IXUSR:
                assert mode == 0o755, (path, oct(mode))
            else:
                assert mode == 0o644, (path, oct(mode))
    assert stat.S_IMODE(next(pristine.glob("solvers/*/libacados_ocp_solver_*.so")).stat().st_mode) == 0o755


def test_two_threads_in_one_controller_get_a_typed_error(cache):
    code = textwrap.dedent(
        """
        import json, threading
        import numpy as np
        import pnmpc
        from pnmpc import ConcurrentStepError, ControllerArgumentError, StepBinding

        def collide(ctrl, second):
            x = np.zeros(ctrl.layout.nx); x[2] = 1.0; x[12:16] = ctrl.platform.hover_thrusts()
            ref, feats = ctrl.hover_reference(), np.zeros((ctrl.N + 1, 0, 6))
            stop, errors = threading.Event(), []

            def loop(call):
                try:
                    for _ in range(20000):
                        if stop.is_set():
                            return
                        call(x, ref, feats)
                except Exception as exc:
                    errors.append(exc)
                    stop.set()

            calls = {
                "step": lambda x, r, f: ctrl.step(x, r, f),
                "reset": lambda x, r, f: ctrl.reset(),
                "split": lambda x, r, f: (ctrl.prepare(r, f), ctrl.feedback(x)),
            }
            threads = [threading.Thread(target=loop, args=(calls[name],)) for name in ("step", second)]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            ctrl.reset()
            after = ctrl.step(x=x, reference=ref, features=feats)  # keywords pass through the guard
            return {"errors": [type(e).__name__ for e in errors],
                    "typed": all(isinstance(e, ControllerArgumentError) for e in errors),
                    "message": str(errors[0]) if errors else "", "after": after.status.name}

        out = {}
        for binding in (StepBinding.EXTENSION, StepBinding.CTYPES):
            ctrl = pnmpc.NMPC(pnmpc.Platform.preset("quad_x"), n_features=0, horizon_steps=5, step_binding=binding)
            for second in ("step", "reset", "split"):
                out[f"{binding.name}-{second}"] = collide(ctrl, second)
        print(json.dumps(out))
        """
    )
    out = run_python(cache.root, code)
    assert len(out) == 6
    for case, res in out.items():
        assert res["errors"] and set(res["errors"]) == {"ConcurrentStepError"} and res["typed"], (case, res)
        assert "while another thread is inside the same controller" in res["message"], case
        assert res["after"] == "SUCCESS", case


# ---------------------------------------------------------------- atomic_build itself (no solver)
FILES = ("lib.so", "data.json")


def fake_build(log: list):
    def build(tmp: Path, final: Path) -> None:
        log.append(tmp)
        (tmp / "lib.so").write_bytes(os.urandom(8192))
        (tmp / "lib.so").chmod(0o700)
        (tmp / "data.json").write_text('{"a": 1}')
        (tmp / "sub").mkdir()
        (tmp / "sub" / "x.c").write_text("int x;")

    return build


def test_verify_entry_names_each_kind_of_damage(tmp_path):
    root, log = tmp_path / "root", []
    final, built, _ = _build_store.atomic_build(root, "k", fake_build(log), FILES)
    assert built and _build_store.verify_entry(final, FILES)[0]["files"].keys() == set(FILES)
    assert _build_store.verify_entry(root / "absent", FILES) == (None, None)
    assert "does not list extra.so" in _build_store.verify_entry(final, (*FILES, "extra.so"))[1]
    damage = {
        "lib.so is missing": lambda: (final / "lib.so").unlink(),
        "lib.so has 10 bytes, its manifest 8192": lambda: os.truncate(final / "lib.so", 10),
        "lib.so does not match its sha256": lambda: _overwrite_middle(final / "lib.so"),
        "data.json cannot be read": lambda: ((final / "data.json").unlink(), (final / "data.json").mkdir()),
        "no pnmpc-build.json: an interrupted build": lambda: (final / "pnmpc-build.json").unlink(),
        "pnmpc-build.json is unreadable": lambda: (final / "pnmpc-build.json").write_bytes(b"\xff\xfe"),
        "not a version-1 manifest": lambda: (final / "pnmpc-build.json").write_text('{"key": "k", "built": 1}'),
        "it is not a directory": lambda: (shutil.rmtree(final), final.write_text("x")),
    }
    for expected, hurt in damage.items():
        hurt()
        manifest, problem = _build_store.verify_entry(final, FILES)
        assert manifest is None and expected in problem, (expected, problem)
        # ... and the next atomic_build repairs it.
        n = len(log)
        again, built, _ = _build_store.atomic_build(root, "k", fake_build(log), FILES)
        assert built and len(log) == n + 1 and _build_store.verify_entry(again, FILES)[0] is not None
    assert sorted(p.name for p in root.iterdir()) == ["k", "k.lock"]


def test_reject_rebuilds_an_entry_that_failed_to_load_once(tmp_path):
    root, log = tmp_path / "root", []
    final, _, _ = _build_store.atomic_build(root, "k", fake_build(log), FILES)
    first = _build_store.entry_id(final)
    _, built, _ = _build_store.atomic_build(root, "k", fake_build(log), FILES, reject="some-other-build")
    assert not built and len(log) == 1
    _, built, _ = _build_store.atomic_build(root, "k", fake_build(log), FILES, reject=first)
    assert built and len(log) == 2 and _build_store.entry_id(final) != first


@pytest.mark.parametrize(
    "umask, dirs, files, executables",
    [(0o022, 0o755, 0o644, 0o755), (0o002, 0o775, 0o664, 0o775), (0o077, 0o700, 0o600, 0o700)],
)
def test_entry_permissions_follow_the_umask(tmp_path, umask, dirs, files, executables):
    old = os.umask(umask)
    try:
        final, _, _ = _build_store.atomic_build(tmp_path / "root", "k", fake_build([]), FILES)
    finally:
        os.umask(old)
    mode = lambda p: stat.S_IMODE(p.stat().st_mode)  # noqa: E731
    assert (mode(final), mode(final / "sub")) == (dirs, dirs)
    assert (mode(final / "data.json"), mode(final / "sub" / "x.c"), mode(final / "pnmpc-build.json")) == (files,) * 3
    assert mode(final / "lib.so") == executables


def test_stale_tmp_directories_are_removed_when_building(tmp_path):
    root = tmp_path / "root"
    root.mkdir()
    hour_ago = time.time() - 2 * 3600

    def tmp_dir(name, old):
        path = root / name
        path.mkdir()
        (path / "partial.c").write_text("int")
        if old:
            os.utime(path, (hour_ago, hour_ago))
        return path

    own = tmp_dir("k.tmp-killed", old=False)  # this key: stale as soon as we hold its lock
    own_damaged = tmp_dir("k.tmp-damaged-1234", old=False)
    old_free = tmp_dir("other.tmp-killed", old=True)
    old_busy = tmp_dir("busy.tmp-building", old=True)  # its lock is held: a build in progress
    young = tmp_dir("young.tmp-building", old=False)
    with open(root / "busy.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        _build_store.atomic_build(root, "k", fake_build([]), FILES)
    assert not own.exists() and not own_damaged.exists() and not old_free.exists()
    assert old_busy.exists() and young.exists()


def test_a_cache_root_that_is_a_file_is_a_typed_error(tmp_path):
    (tmp_path / "root").write_text("x")
    with pytest.raises(SolverBuildError, match="cannot create the solver cache"):
        _build_store.atomic_build(tmp_path / "root", "k", fake_build([]), FILES)


def test_a_build_that_does_not_produce_its_files_leaves_nothing(tmp_path):
    root = tmp_path / "root"
    with pytest.raises(SolverBuildError, match=r"did not produce data.json"):
        _build_store.atomic_build(root, "k", lambda tmp, final: (tmp / "lib.so").write_text("x"), FILES)
    assert sorted(p.name for p in root.iterdir()) == ["k.lock"]


def test_a_failed_compilation_names_the_compilers_first_error_on_the_first_line():
    from pnmpc._solver_cache import first_error_line

    output = (
        "gcc -O3 -c a.c\nIn file included from a.c:1:\n"
        "cc: error: unrecognized command-line option '-fx'\nmake: *** [a.o] Error 1\n"
    )
    assert first_error_line(output) == "cc: error: unrecognized command-line option '-fx'"
    assert first_error_line("just a warning\n\nlast words\n") == "last words"
    assert (
        first_error_line("gcc -Werror=implicit -c a.c\na.c:3:5: error: x undeclared\n")
        == "a.c:3:5: error: x undeclared"
    )
    assert first_error_line("") == "no output"
    assert len(first_error_line("error: " + "x" * 1000)) == 200
