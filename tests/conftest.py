"""Test-session guards for MPI runs.

* Under ``mpirun -n N`` (N > 1) the session must be started with ``--with-mpi``: pytest-mpi
  otherwise skips every MPI test and exits 0, which would hide a broken parallel path.
* A failure on one rank aborts the whole job (``MPI.COMM_WORLD.Abort``) after printing the
  report, instead of leaving the other ranks waiting in a collective until CI times out.
* pytest-mpi's closing "MPI Information" section (on every rank: the MPI library's whole build
  configuration, MPICH's ``MPICH CC: ...`` lines, and mpi4py's settings) is replaced by one
  line from rank 0.
* Under pytest-xdist (``make test-serial``: a worker per core) a test marked ``alone`` runs with
  no other test beside it: it starts 2 ranks and times them (a signal's stop within seconds, a
  checkpoint before Open MPI's SIGKILL), and beside another test they would share 2 cores with
  it.  (A 1-rank test that starts a child waits for it: the child has the worker's core.)
  Each worker holds a shared lock on
  one file while it runs a test, an ``alone`` test the exclusive one; a second lock, taken
  briefly by every test, lets a waiting ``alone`` test in before the next shared one.
* Open MPI's start-up on one rank without mpirun (a singleton) puts its own variables
  (``OMPI_MCA_ess=singleton``, ``PMIX_SERVER_URI*``, ...) into the C environment, unseen by
  ``os.environ`` and inherited by every child: an ``mpirun`` started by an xdist worker (a child
  of the controller) then exits 1 without a word.  They are removed here, after MPI started.
"""

import ctypes
import fcntl
import os
import sys
import tempfile

import pytest
from mpi4py import MPI


def _drop_singleton_environment():
    """Unset what the MPI library's one-rank start-up added to the C environment: the variables
    there that ``os.environ`` (the environment Python started with, and its own changes) lacks."""
    if MPI.COMM_WORLD.Get_size() > 1:
        return
    environ = ctypes.POINTER(ctypes.c_char_p).in_dll(ctypes.CDLL(None), "environ")
    added, i = [], 0
    while environ[i] is not None:
        key = environ[i].split(b"=", 1)[0].decode(errors="surrogateescape")
        if key not in os.environ:
            added.append(key)
        i += 1
    for key in added:
        os.unsetenv(key)


_drop_singleton_environment()


def pytest_configure(config):
    config.addinivalue_line("markers", "mpi4: the 4-rank (2x2 pencil) check, run by make test-mpi4")
    config.addinivalue_line("markers", "alone: under pytest-xdist, run with no other test beside "
                            "it (it starts 2 ranks and times them)")
    if MPI.COMM_WORLD.Get_size() > 1 and not config.getoption("--with-mpi", default=False):
        raise pytest.UsageError("running on %d ranks without --with-mpi would skip every MPI test"
                                % MPI.COMM_WORLD.Get_size())


def _lock_path(config, name):
    return os.path.join(tempfile.gettempdir(), "phagompi-xdist-%s-%s.lock"
                        % (config.workerinput["testrunuid"], name))


def _lock(config, name, mode):
    fd = os.open(_lock_path(config, name), os.O_RDWR | os.O_CREAT, 0o600)
    fcntl.flock(fd, mode)
    return fd


def pytest_unconfigure(config):
    if hasattr(config, "workerinput"):                # an xdist worker, its tests done
        for name in ("door", "run"):
            try:
                os.unlink(_lock_path(config, name))
            except OSError:
                pass


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    if not hasattr(item.config, "workerinput"):
        yield
        return
    alone = item.get_closest_marker("alone") is not None
    door = _lock(item.config, "door", fcntl.LOCK_EX)
    try:
        held = _lock(item.config, "run", fcntl.LOCK_EX if alone else fcntl.LOCK_SH)
    finally:
        os.close(door)
    try:
        yield
    finally:
        os.close(held)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    comm = MPI.COMM_WORLD
    if report.failed and comm.Get_size() > 1:
        sys.stderr.write("\n[rank %d] FAILED %s (%s)\n%s\n[rank %d] aborting the MPI job\n"
                         % (comm.Get_rank(), item.nodeid, report.when, report.longreprtext,
                            comm.Get_rank()))
        sys.stderr.flush()
        comm.Abort(1)


_MPI_TESTS_PASSED = []


def pytest_runtest_logreport(report):
    if report.when == "call" and report.passed and "mpi" in report.keywords:
        _MPI_TESTS_PASSED.append(report.nodeid)


def pytest_sessionfinish(session, exitstatus):
    comm = MPI.COMM_WORLD
    if comm.Get_size() > 1 and not _MPI_TESTS_PASSED:
        if comm.Get_rank() == 0:
            sys.stderr.write("\nno MPI test ran on %d ranks: failing the session\n" % comm.Get_size())
        session.exitstatus = 1


@pytest.hookimpl(tryfirst=True)
def pytest_terminal_summary(terminalreporter, exitstatus, config):
    for plugin in config.pluginmanager.get_plugins():
        if type(plugin).__name__ == "MPIPlugin" and hasattr(plugin, "_is_testing_mpi"):
            if plugin._is_testing_mpi and MPI.COMM_WORLD.Get_rank() == 0:
                vendor, version = MPI.get_vendor()
                terminalreporter.write_line(
                    "MPI: %s %s, %d rank(s)" % (vendor, ".".join(map(str, version)),
                                                MPI.COMM_WORLD.Get_size()))
            plugin._is_testing_mpi = False      # its summary prints only under this flag
