"""How the suite runs on parallel workers: ROS domains apart, realtime graphs one at a time, and
each costly module fixture built once.

``make test`` runs the suite on pytest-xdist workers (``-n N --dist loadgroup``), processes of
their own that each run one test at a time; the tests of one ``xdist_group`` run on one worker, in
one go.

* The ROS tests each start a graph in a fresh domain from `ifir_ros.supervisor.fresh_domain_id`,
  which only keeps the ids of one process apart: two workers could pick the same domain at the
  same time and hear each other's joint states. Each worker draws from its own share of [1, 100],
  and a node that picks no domain (ROS_DOMAIN_ID unset would be domain 0 for every worker) joins
  the first id of that share.
* A graph paced by the wall clock (a ``realtime`` test) keeps more than a core busy (the bridge
  and the controller at 1 kHz take about half a core each, and the test's own recorder of their
  topics its share): two at once on a 2-core machine starve each other into aborts. They form one
  group, which runs beside the rest.
* A module-scoped fixture is built once per worker that runs a test using it: the tests of the
  costly ones (`SHARED_FIXTURES`) form a group each, so it is built once per run.
"""
import itertools
import os
import sys

import pytest

import ifir_ros.supervisor as supervisor

# Module fixtures that take seconds or more, each shared by several tests of its module.
SHARED_FIXTURES = ('route', 'noisy', 'nominal', 'trained', 'mimo3_plain_exchange')


def _worker():
    """(index, count) of this pytest-xdist worker; None outside a parallel run."""
    name = os.environ.get('PYTEST_XDIST_WORKER', '')
    if not name.startswith('gw'):
        return None
    return int(name[2:]), int(os.environ['PYTEST_XDIST_WORKER_COUNT'])


def _use_worker_domains(index, count):
    """Give this worker the domain ids in [1, 100] congruent to ``index`` modulo ``count``: the
    first as ROS_DOMAIN_ID, the others to `supervisor.fresh_domain_id`, which walks them from an
    offset taken from the pid (two runs side by side start at different ids)."""
    own = list(range(1 + index, 101, count))
    assert len(own) >= 2, f'{count} workers leave worker {index} fewer than 2 ROS domains'
    os.environ['ROS_DOMAIN_ID'] = str(own[0])
    fresh = own[1:]
    start = os.getpid() % len(fresh)
    ids = itertools.cycle(fresh[start:] + fresh[:start])
    shared = supervisor.fresh_domain_id
    # A module that imported the function by name before this file ran would keep the shared one.
    early = [name for name, module in list(sys.modules.items())
             if module is not supervisor and getattr(module, 'fresh_domain_id', None) is shared]
    assert not early, f'imported fresh_domain_id before test/conftest.py: {early}'

    def fresh_domain_id():
        """A ROS_DOMAIN_ID in [1, 100] that no other worker of this run uses: the next of this
        worker's share, which it walks through before one repeats."""
        return next(ids)

    supervisor.fresh_domain_id = fresh_domain_id


WORKER = _worker()
if WORKER is not None:
    _use_worker_domains(*WORKER)


def pytest_collection_modifyitems(config, items):
    """Put the realtime tests in one xdist group, and the tests of each shared fixture in one."""
    for item in items:
        if item.get_closest_marker('xdist_group') is not None:
            continue
        if item.get_closest_marker('realtime') is not None:
            item.add_marker(pytest.mark.xdist_group('realtime'))
            continue
        shared = [name for name in SHARED_FIXTURES if name in item.fixturenames]
        if shared:
            item.add_marker(pytest.mark.xdist_group(f'{item.module.__name__}.{shared[0]}'))
