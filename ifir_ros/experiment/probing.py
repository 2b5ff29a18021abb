"""The experiment's probe: the probe runtime on the simulator in the training setup, in lockstep."""
import os
import time

from ifir_ros.core.errors import InputError
from ifir_ros.formats.probe_file import save_probe_data
from ifir_ros.params.nodes import probe_config
from ifir_ros.runtime.lockstep import SIM_DT, run_probe
from ifir_ros.runtime.probe import ProbeRuntime
from ifir_ros.experiment.progress import Progress
from ifir_ros.experiment.setup_config import make_sim

__all__ = ['probe']


def probe(setup, out_dir, say):
    """Run the probe in the training setup; returns ProbeData (also written to out_dir/probe.npz)."""
    sim = make_sim(setup, 'train')
    runtime = ProbeRuntime(probe_config(setup.probe, payload=setup.exp['train.payload']))
    t0 = time.perf_counter()
    seconds = runtime.total * SIM_DT
    with Progress(say, 'probe', fraction=lambda: runtime.progress,
                  detail=lambda f: f'{f * seconds:.0f} of {seconds:.0f} s of data'):
        result = run_probe(sim, runtime)
    if result.error:
        raise InputError('probe', f'the simulator aborted while probing: {result.error}')
    data = result.to_probe_data()
    save_probe_data(os.path.join(out_dir, 'probe.npz'), data)
    say(f'probe: {data.u.shape[0] * data.ts:.0f} s of data ({data.u.shape[1]} channel(s)) in '
        f'{time.perf_counter() - t0:.1f} s wall')
    return data
