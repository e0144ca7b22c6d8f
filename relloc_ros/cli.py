"""The ``relloc`` command: offline studies and tools around the estimator.

Subcommands
    demo        live demo: sim_node and estimator_node over DDS, scored against ground truth.
    mc          Monte Carlo study on the paper's simulated scenarios, a table per filter.
    record-sim  write a bag straight from the simulator (no DDS), deterministic for a seed.
    eval        run the filters offline over a bag (the node's code path) and score them.
    play        publish a bag's messages with their timing, and /clock.
    record      record live topics into a bag.
    mrclam      convert one ordered robot pair (or --team: all five) of UTIAS MRCLAM into a bag.
    mrclam-report  every ordered pair of an MRCLAM dataset through the filters, tables, plots.
    mrclam-calibrate  each robot's camera and odometry against the Vicon truth: range and
                bearing biases, latency; dead-reckoning error growth.
    bench       performance benchmarks against baselines measured in the same run.
    gains       the scheduled observer's table of steady-state gains (JSON and a C header).
    warm-up     compile the numba kernels into their cache, once after an install.
    topic       list, echo and hz of live topics, laid out as ros2 topic does (no ROS install).
    view        live view in Foxglove: estimates, ellipses, truth and errors over WebSocket.
"""
from __future__ import annotations

import argparse
from collections.abc import Sequence
import json
import math
import os
from pathlib import Path
import sys
from typing import Any

from relloc_ros.core.config import EstimatorConfig, FilterKind
from relloc_ros.core.errors import ConfigError, RellocError
from relloc_ros.sim import SCENARIO_NAMES, SimConfig, VelocitySchedule

#: Filter configurations ``relloc mc --filter`` knows, by label.
MC_FILTERS = {
    'ekf': {'filter': 'ekf'},
    'iekf': {'filter': 'iekf', 'range_bearing_form': 'converted'},
    'iekf-direct': {'filter': 'iekf', 'range_bearing_form': 'direct'},
    'iekf-scheduled': {'filter': 'iekf_scheduled', 'range_bearing_form': 'converted'},
}


class _Progress:
    """A one-line progress bar on stderr, drawn only when stderr is a terminal."""

    def __init__(self, label: str, enabled: bool) -> None:
        self._label = label
        self._enabled = enabled

    def __call__(self, done: int, total: int) -> None:
        if not self._enabled:
            return
        width = 30
        filled = int(width * done / total)
        sys.stderr.write(f'\r{self._label} [{"#" * filled}{"." * (width - filled)}] '
                         f'{done}/{total}')
        if done == total:
            sys.stderr.write('\n')
        sys.stderr.flush()


#: What ``relloc mc --filter all`` runs (the scheduled observer only when named).
MC_ALL = ('ekf', 'iekf', 'iekf-direct')


def _mc_filters(names: Sequence[str], model: str, gain_table: str = '', hypotheses: int = 1,
                heading_variance: float | None = None) -> list[tuple[str, EstimatorConfig]]:
    """Return the study's (label, config) pairs; with hypotheses > 1 each beside its bank."""
    out = []
    for name in names:
        labels = list(MC_ALL) if name == 'all' else [name]
        for label in labels:
            if model == 'position' and label == 'iekf-direct':
                continue  # identical to 'iekf' without range-bearing sightings
            extra = {'gain_table': gain_table} if label == 'iekf-scheduled' else {}
            cfg = EstimatorConfig.from_mapping(
                {**MC_FILTERS[label], 'measurement_model': model, 'process_noise_mode': 'fixed',
                 **extra})
            if heading_variance is not None:
                cfg = cfg.replace(
                    initial_covariance=(*cfg.initial_covariance[:3], heading_variance),
                    init_heading_variance=heading_variance)
            out.append((label, cfg))
            if hypotheses > 1:
                out.append((f'{label} x{hypotheses}', cfg.replace(heading_hypotheses=hypotheses)))
    return out


def _study_table(filters: list[tuple[str, EstimatorConfig]], sim_config: SimConfig,
                 workdir: Path) -> list[tuple[str, EstimatorConfig]]:
    """Give iekf-scheduled without a gain table one built for the study (relloc gains' grid)."""
    from relloc_ros.filters import scheduled
    out = []
    for label, cfg in filters:
        if scheduled.is_scheduled(cfg) and not cfg.gain_table:
            path = workdir / f'gains-{cfg.measurement_model.value}.json'
            table = scheduled.build(cfg, odometry_period=1.0 / sim_config.odom_rate_hz)
            table.write(path)
            print(f'relloc mc: {label}: built a gain table for the study ({table.covered} '
                  f'entries; relloc gains --out writes one to keep)', file=sys.stderr)
            cfg = cfg.replace(gain_table=str(path))
        out.append((label, cfg))
    return out


def _start_cells(row: dict[str, object]) -> tuple[str, str]:
    """Return the start's two cells of a row ('-' where the study did not compute them)."""
    rmse, converge = row['start_heading_rmse_deg'], row['converge_time_s']
    if rmse is None or converge is None:
        return '-', '-'
    return f'{rmse:.2f}', f'{converge:.2f}'


def _format_table(rows: list[dict[str, object]]) -> str:
    from relloc_ros.eval.tables import text_table
    head = ('filter', 'pos RMSE m', 'head RMSE deg', 'NEES mean', 'NEES band 95%',
            'runs in 95%', 'gain spread', 'converged', 'head RMSE 0-10 s deg', 'converge s')
    lines = []
    for r in rows:
        band = r['nees_band_95']
        assert isinstance(band, list)
        lines.append((str(r['label']), f'{r["position_rmse_m"]:.4f}',
                      f'{r["heading_rmse_deg"]:.3f}', f'{r["nees_mean"]:.3f}',
                      f'[{band[0]:.2f}, {band[1]:.2f}]', f'{r["runs_in_95"]:.2f}',
                      f'{r["gain_spread"]:.2e}', f'{r["converged"]}/{r["runs"]}',
                      *_start_cells(r)))
    return text_table(head, lines)


def cmd_mc(args: argparse.Namespace) -> int:
    """Run ``relloc mc``."""
    from relloc_ros.studies.montecarlo import run_study
    schedule = VelocitySchedule.by_name(args.scenario, args.duration)
    sim_config = SimConfig(duration_s=args.duration, odom_rate_hz=args.odom_rate,
                           sighting_rate_hz=args.sighting_rate)
    import tempfile
    filters = _mc_filters(args.filter, args.model, args.gain_table or '',
                          args.heading_hypotheses, args.initial_heading_variance)
    progress = _Progress(f'mc {args.scenario} {args.model}', sys.stderr.isatty())
    with tempfile.TemporaryDirectory(prefix='relloc-mc-') as tmp:
        filters = _study_table(filters, sim_config, Path(tmp))
        study = run_study(filters, schedule, sim_config, args.runs, args.init, args.seed,
                          progress=progress,
                          start_figures=args.start_figures or args.heading_hypotheses > 1)
    rows = [s.as_dict() for s in study.summaries]
    if args.json:
        print(json.dumps({'scenario': args.scenario, 'model': args.model, 'runs': args.runs,
                          'init': args.init, 'seed': args.seed, 'filters': rows}, indent=2))
    else:
        print(f'relloc mc: scenario {args.scenario}, model {args.model}, {args.runs} runs, '
              f'init {args.init}, seed {args.seed}, {args.duration:g} s; errors over the '
              f'second half')
        print(_format_table(rows))
        for r in rows:
            if r.get('scheduled_fraction') is not None:
                print(f'{r["label"]}: on the table {100 * r["scheduled_fraction"]:.1f}% of the '
                      f'samples; first switch at {r["first_switch_s"]:.2f} s (median), '
                      f'{r["switches_back"]:.2f} switches back per run')
    for label, reason in study.fallbacks.items():
        print(f'relloc mc: {label} ran run by run (no batch path: {reason})', file=sys.stderr)
    if args.plot:
        from relloc_ros.eval.plots import plot_errors_and_gains
        first = {label: traces[0] for label, traces in study.traces.items()}
        overlays = {'iekf': 'iekf-scheduled'} if {'iekf', 'iekf-scheduled'} <= set(first) else {}
        plot_errors_and_gains(first, args.plot,
                              f'{args.scenario}, {args.model}: run 0 (seed {args.seed})',
                              overlays)
        print(f'wrote {args.plot}', file=sys.stderr)
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """Run ``relloc demo``."""
    from relloc_ros.ros.demo import format_result, format_team_result, run_demo, run_team_demo
    if args.team is not None:
        if args.team < 2 or args.team > 8:
            raise ConfigError(f'--team: 2 to 8 robots, got {args.team}')
        print(f'relloc demo: sim_node (team of {args.team}) + one estimator_node per robot '
              f'({args.filter}) for {args.duration:g} s on ROS_DOMAIN_ID {args.domain_id}, '
              'localhost only ...', file=sys.stderr)
        team = run_team_demo(args.filter, args.team, args.duration, args.domain_id,
                             Path(args.log_dir))
        print(json.dumps(team, indent=2) if args.json else format_team_result(team))
        return 0
    print(f'relloc demo: sim_node + estimator_node ({args.filter}, {args.model}) for '
          f'{args.duration:g} s on ROS_DOMAIN_ID {args.domain_id}, localhost only ...',
          file=sys.stderr)
    result = run_demo(args.filter, args.model, args.duration, args.plot, args.domain_id,
                      Path(args.log_dir))
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(format_result(result))
        if args.plot:
            print(f'wrote {args.plot}')
    return 0


def cmd_record_sim(args: argparse.Namespace) -> int:
    """Run ``relloc record-sim``: a pair bag, or with ``--team N`` a team bag."""
    import numpy as np
    if args.team is not None:
        return _record_team_sim(args)
    refused = [f'--{name.replace("_", "-")}' for name in _TEAM_ONLY
               if getattr(args, name) is not None]
    if refused:
        raise ConfigError(f'{", ".join(refused)}: only with --team')

    from relloc_ros.dataio.bags import write_sim_bag
    from relloc_ros.sim import simulate
    scenario = args.scenario or 'permanent'
    schedule = VelocitySchedule.by_name(scenario, args.duration)
    cfg = SimConfig(duration_s=args.duration, odom_rate_hz=args.odom_rate or 100.0,
                    sighting_rate_hz=args.sighting_rate or 20.0,
                    start_ns=int(round(args.start * 1e9)),
                    local_odom_noise=args.local_odom_noise or (0.0,) * 4,
                    target_odom_noise=args.target_odom_noise or (0.0,) * 4)
    sim = simulate(schedule, cfg, np.random.default_rng(args.seed))
    n = write_sim_bag(args.out, sim)
    print(f'wrote {args.out}: {n} messages, {scenario}, {args.duration:g} s, '
          f'seed {args.seed}')
    return 0


#: record-sim options of team bags only (their defaults are None).
_TEAM_ONLY = ('truth_rate', 'field_of_view', 'max_range', 'miss_probability', 'process_noise')
#: record-sim options of pair bags only.
_PAIR_ONLY = ('scenario', 'local_odom_noise', 'target_odom_noise')


def _record_team_sim(args: argparse.Namespace) -> int:
    """Write a simulated team's bag (``relloc record-sim --team N``)."""
    import numpy as np

    from relloc_ros.dataio.teambag import sim_recording, write_team_bag
    from relloc_ros.sim.team import simulate_team, TeamSimConfig
    refused = [f'--{name.replace("_", "-")}' for name in _PAIR_ONLY
               if getattr(args, name) is not None]
    if refused:
        raise ConfigError(f'{", ".join(refused)}: not with --team (pair bags only)')
    defaults = TeamSimConfig()
    odom_rate = args.odom_rate or defaults.odom_rate_hz
    options: dict[str, Any] = {
        'robots': args.team, 'duration_s': args.duration, 'odom_rate_hz': odom_rate,
        'sighting_rate_hz': args.sighting_rate or defaults.sighting_rate_hz,
        'start_ns': int(round(args.start * 1e9))}
    if args.field_of_view is not None:
        options['field_of_view'] = math.radians(args.field_of_view)
    for name in ('max_range', 'miss_probability'):
        if getattr(args, name) is not None:
            options[name] = getattr(args, name)
    if args.process_noise is not None:
        options['process_noise'] = tuple(args.process_noise)
    cfg = TeamSimConfig(**options)
    truth_rate = args.truth_rate or min(odom_rate, 50.0)
    every = odom_rate / truth_rate
    if abs(every - round(every)) > 1e-9 or round(every) < 1:
        raise ConfigError(f'--truth-rate ({truth_rate:g} Hz) must divide the odometry rate '
                          f'({odom_rate:g} Hz)')
    sim = simulate_team(cfg, np.random.default_rng(args.seed))
    n = write_team_bag(args.out, sim_recording(sim, int(round(every))))
    print(f'wrote {args.out}: {n} messages, team of {args.team}, {args.duration:g} s, '
          f'seed {args.seed} ({sim.z.shape[0]} sightings; odometry {odom_rate:g} Hz, truth '
          f'{truth_rate:g} Hz)')
    return 0


EVAL_FILTERS = ('iekf', 'ekf')


def _eval_configs(args: argparse.Namespace) -> dict[str, EstimatorConfig]:
    from relloc_ros.dataio.paramsfile import node_parameters, without_ros_parameters
    base = without_ros_parameters(node_parameters(args.params_file)) if args.params_file else {}
    names = EVAL_FILTERS if args.filter == 'all' else (args.filter,)
    if args.filter == 'configured':
        return {str(base.get('filter', 'iekf')): EstimatorConfig.from_mapping(base)}
    return {name: EstimatorConfig.from_mapping({**base, 'filter': name}) for name in names}


def _format_eval(result: dict[str, object]) -> str:
    from relloc_ros.eval.tables import cell, text_table
    head = ('filter', 'pos RMSE m', 'head RMSE deg', 'NEES mean', 'NEES in 95%', 'updates',
            'estimates', 'scored')
    rows = []
    for label, r in result.items():
        if not isinstance(r, dict) or 'position_rmse_m' not in r:
            continue
        rows.append((label, cell(r['position_rmse_m'], '.4f'), cell(r['heading_rmse_deg'], '.3f'),
                     cell(r['nees_mean'], '.3f'), cell(r['nees_in_95'], '.3f'),
                     cell(r['updates'], 'd'), cell(r['estimates'], 'd'), cell(r['scored'], 'd')))
    return text_table(head, rows)


def _plot_path(plot: str, bag: str, several: bool) -> str:
    """Return the plot file of one bag: ``plot`` itself, or ``STEM_BAGNAME.png`` for several."""
    if not several:
        return plot
    p = Path(plot)
    return str(p.with_name(f'{p.stem}_{Path(bag).resolve().name}{p.suffix or ".png"}'))


def _export_dir(export: str, bag: str, several: bool) -> Path:
    """Return the export directory of one bag: ``export`` itself, or ``export/BAGNAME``."""
    return Path(export) / Path(bag).resolve().name if several else Path(export)


def _self_check_text(label: str, check: dict[str, object]) -> str:
    band = check['band']
    mean = check['nis_mean']
    inside = check['windows_inside']
    pscale = check['pscale']
    assert isinstance(band, list) and isinstance(pscale, dict)
    z_all, p_inside = pscale['z_all'], pscale['checks_inside']
    return (f'self-check {label}: {check["verdict"]} (NIS {check["nis_verdict"]} over '
            f'{check["windows"]} windows of {check["window"]} sightings, 99% band '
            f'{band[0]:.2f}..{band[1]:.2f}'
            + ('' if inside is None else f', {100 * float(inside):.0f}% inside')
            + ('' if mean is None else f'; mean of all {check["sightings"]}: {mean:.2f}')
            + f'. P-scale {pscale["verdict"]}: Z over the last (up to) {pscale["window"]} '
            f'sightings against +-{pscale["bound"]:.2f}'
            + ('' if p_inside is None else f', {100 * float(p_inside):.0f}% of the checks inside')
            + ('' if z_all is None else f'; Z of all {pscale["scored"]}: {z_all:.2f}')
            + ')')


def _window_text(window: list[float | None]) -> str:
    skip, until = window
    if not skip and until is None:
        return 'scored over the whole run'
    return (f'scored from {skip or 0.0:g} s' + ('' if until is None else f' to {until:g} s')
            + " after the bag's first message")


def cmd_eval(args: argparse.Namespace) -> int:
    """Run ``relloc eval`` on each bag in turn: a table (or a JSON object) per bag.

    A bag that cannot be read is reported on stderr and the others are still evaluated; the
    exit code is then 2.
    """
    from relloc_ros.eval.bag_eval import evaluate, Window
    window = Window(args.skip, args.until)
    configs = ({args.estimate_topic: EstimatorConfig()} if args.estimate_topic
               else _eval_configs(args))
    several = len(args.bags) > 1
    failed = 0
    for k, bag in enumerate(args.bags):
        export_dir = _export_dir(args.export, bag, several) if args.export else None
        from relloc_ros.dataio.teambag import is_team_bag
        if is_team_bag(bag) and not args.estimate_topic:
            failed += _eval_team(bag, configs, window, args, k, several)
            continue
        try:
            result = evaluate(bag, configs, args.estimate_topic, keep_traces=bool(args.plot),
                              window=window, export_dir=export_dir)
        except RellocError as err:
            text = str(err)  # (a bag's errors name the bag already)
            print(f'relloc eval: error: {text if text.startswith(bag) else f"{bag}: {text}"}',
                  file=sys.stderr)
            failed += 1
            continue
        except OSError as err:  # the export directory
            print(f'relloc eval: error: {bag}: cannot write the export: {err}', file=sys.stderr)
            failed += 1
            continue
        traces = result.pop('traces', None)
        recorded = result.pop('recorded', None)
        checks = result.pop('self_checks', None)
        rate = result['messages'] / result['seconds'] if result['seconds'] > 0 else math.inf
        if args.json:
            # one bag: one indented object; several: one object per line (JSON Lines)
            print(json.dumps({'bag': bag, **result}) if several
                  else json.dumps(result, indent=2), flush=True)
        else:
            mode = (f'recorded estimates on {args.estimate_topic}' if args.estimate_topic
                    else 'offline filters, ticks as the node')
            print(('\n' if k else '')
                  + f'relloc eval {bag}: {mode}; {result["messages"]} messages in '
                  f'{result["seconds"]:.2f} s ({rate:,.0f} messages/s); '
                  + _window_text(result['window_s']))
            if not result['has_ground_truth']:
                print('no /ground_truth/relative_pose in the bag: nothing to score against '
                      '(estimates and updates only)')
            print(_format_eval(result), flush=True)
            for label, r in result.items():
                check = r.get('self_check') if isinstance(r, dict) else None
                if check:
                    print(_self_check_text(label, check), flush=True)
            if 'exported' in result:
                print(f'exported {len(result["exported"])} files to {export_dir}', flush=True)
        if args.plot and checks:
            # the self-check: beside the error plot, or in its place without ground truth
            from relloc_ros.eval import plots
            out = _plot_path(args.plot, bag, several)
            if traces:
                out = str(Path(out).with_name(f'{Path(out).stem}_nis{Path(out).suffix}'))
            plots.plot_self_check(checks, out, f'relloc eval {Path(bag).name}: self-check')
            print(f'wrote {out}', file=sys.stderr)
        if args.plot and (traces or recorded is not None):
            from relloc_ros.eval import plots
            out = _plot_path(args.plot, bag, several)
            title = f'relloc eval {Path(bag).name}'
            if recorded is not None:
                truth_ns, truth, stamps, est, cov = recorded
                if truth_ns.size < 2 or stamps.size == 0:
                    print(f'relloc eval: {bag}: no plot (no ground truth or no estimates on '
                          f'{args.estimate_topic})', file=sys.stderr)
                    continue
                plots.plot_live_run(truth_ns, truth, stamps, est, cov, out,
                                    f'{title}: {args.estimate_topic}')
            else:
                plots.plot_errors_and_gains(traces, out, title)
            print(f'wrote {out}', file=sys.stderr)
    return 2 if failed else 0


def _eval_team(bag: str, configs: dict[str, EstimatorConfig], window: Any,
               args: argparse.Namespace, k: int, several: bool) -> int:
    """Evaluate one team bag (eval.team_eval): every (observer, teammate); 1 on an error."""
    from relloc_ros.eval.team_eval import evaluate_team, format_team, TEAM_DEFAULTS
    configs = {label: cfg for label, cfg in configs.items()
               if cfg.filter is not FilterKind.IEKF_SCHEDULED}
    if not args.params_file:
        # the team's gate and restarts (config/team.yaml), as the team launch runs them
        configs = {label: cfg.replace(**TEAM_DEFAULTS) for label, cfg in configs.items()}
    if not configs:
        print(f'relloc eval: error: {bag}: a team bag runs iekf or ekf', file=sys.stderr)
        return 1
    if args.plot or args.export:
        print(f'relloc eval: {bag}: a team bag: --plot and --export are for pair bags; scoring '
              'only', file=sys.stderr)
    try:
        result = evaluate_team(bag, configs, window)
    except RellocError as err:
        print(f'relloc eval: error: {bag}: {err}', file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps({'bag': bag, **result}) if several else json.dumps(result, indent=2),
              flush=True)
        return 0
    rate = result['messages'] / result['seconds'] if result['seconds'] > 0 else math.inf
    print(('\n' if k else '') + f'relloc eval {bag}: team of {len(result["robots"])} '
          f'({", ".join(result["robots"])}), each robot observing every teammate; '
          f'{result["messages"]} messages in {result["seconds"]:.2f} s ({rate:,.0f} '
          f'messages/s); ' + _window_text(result['window_s']))
    if not result['has_ground_truth']:
        print('no /ground_truth/L/T in the bag: nothing to score against')
    print(format_team(result), flush=True)
    return 0


def cmd_warm_up(args: argparse.Namespace) -> int:
    """Run ``relloc warm-up``: compile every numba function into its cache, once."""
    import tempfile
    import time

    from relloc_ros.dataio.bags import write_sim_bag
    from relloc_ros.estimator import engine
    from relloc_ros.eval.bag_eval import evaluate
    from relloc_ros.sim import simulate
    import numpy as np
    from relloc_ros.estimator import team_engine
    t0 = time.perf_counter()
    engine.warm_up()
    team_engine.warm_up()
    # the bag readers' compiled loops (dataio.mcap, dataio.cdr), with the argument types of a
    # real bag: a 2 s simulated bag evaluated once
    with tempfile.TemporaryDirectory(prefix='relloc-warm-up-') as tmp:
        sim = simulate(VelocitySchedule.by_name('permanent', 2.0), SimConfig(duration_s=2.0),
                       np.random.default_rng(0))
        write_sim_bag(Path(tmp) / 'bag', sim)
        evaluate(str(Path(tmp) / 'bag'), {'iekf': EstimatorConfig()})
    print(f'relloc warm-up: compiled kernels ready in {time.perf_counter() - t0:.1f} s')
    return 0


def cmd_play(args: argparse.Namespace) -> int:
    """Run ``relloc play``."""
    from relloc_ros.ros.bagtools import play
    return play(args.bag, rate=args.rate, loop=args.loop, start_offset=args.start_offset,
                topics=args.topics, clock=not args.no_clock, delay=args.delay,
                wait_for=args.wait_for, progress=not args.quiet)


def cmd_record(args: argparse.Namespace) -> int:
    """Run ``relloc record``."""
    from relloc_ros.ros.bagtools import record
    return record(args.out, args.topics, duration=args.duration, use_sim_time=args.use_sim_time,
                  progress=not args.quiet)


def cmd_mrclam(args: argparse.Namespace) -> int:
    """Run ``relloc mrclam``: one ordered pair, or with ``--team`` the whole team."""
    from relloc_ros.studies.mrclam import load_dataset, pair, write_pair_bag
    if args.team:
        if args.observer is not None or args.target is not None:
            raise ConfigError('--observer and --target: not with --team (it takes every robot)')
        return _mrclam_team(args)
    if args.observer is None or args.target is None:
        raise ConfigError('--observer and --target are required (or --team)')
    data = pair(load_dataset(args.dataset), args.observer, args.target)
    n = write_pair_bag(args.out, data)
    truth = 'with' if data.truth_ns.size else 'without'
    print(f'wrote {args.out}: robot {args.observer} observing robot {args.target}, {n} messages '
          f'({data.sighting_ns.size} sightings, {data.reciprocal_ns.size} reciprocal, '
          f'{truth} ground truth; {data.misreads} misread barcodes ignored)')
    return 0


def _mrclam_team(args: argparse.Namespace) -> int:
    """Write an MRCLAM dataset's whole team as a team bag (``relloc mrclam --team``)."""
    from relloc_ros.dataio.teambag import write_team_bag
    from relloc_ros.studies.mrclam import load_dataset, robot_name, team
    data = team(load_dataset(args.dataset))
    n = write_team_bag(args.out, data.recording)
    rec = data.recording
    truth = sum(len(s) for s in rec.truth.values())
    print(f'wrote {args.out}: team of {len(rec.names)} ({", ".join(rec.names)}), {n} messages '
          f'({sum(len(s) for s in rec.sightings.values())} sightings, '
          + (f'{truth} ground truth poses' if truth else 'without ground truth') + ')')
    for number, c in data.counts.items():
        print(f'  {robot_name(number)}: {c.sightings} sightings of robots; dropped '
              f'{c.landmarks} of landmarks, {c.unknown} misread barcodes'
              + (f', {c.own} of its own barcode' if c.own else ''))
    return 0


#: Configurations ``relloc mrclam-report`` compares, on top of config/mrclam.yaml.
MRCLAM_VARIANTS: dict[str, dict[str, object]] = {
    'default (mrclam.yaml)': {},
    'no reciprocal': {'use_reciprocal': False},
    'direct range-bearing': {'range_bearing_form': 'direct'},
    'ekf': {'filter': 'ekf'},
    'no gate': {'gate_threshold': 0.0},
    'fixed process noise': {'process_noise_mode': 'fixed'},
    'no range calibration': {'range_correction': [0.0, 0.0], 'range_noise_model': [0.0, 0.0],
                             'measurement_noise': [0.02, 2e-4, 2e-4]},
    'no odometry calibration': {'odometry_delay': 0.0, 'odometry_scale': [1.0, 1.0]},
    'no camera latency': {'sighting_delay': 0.0},
    'one heading hypothesis': {'heading_hypotheses': 1, 'start_from_reciprocal': False},
    'no misidentification check': {'misidentification_check': False},
    'no restart when lost': {'lost_position_sigma': 0.0},
    'start from own sighting': {'start_from_reciprocal': False},
}


def _mrclam_params(args: argparse.Namespace) -> dict[str, Any]:
    """Return the estimator parameters of --params-file, by default config/mrclam.yaml."""
    from relloc_ros.dataio.paramsfile import node_parameters, without_ros_parameters
    from relloc_ros.dataio.paths import share_file
    return without_ros_parameters(
        node_parameters(args.params_file or share_file('config/mrclam.yaml')))


def cmd_mrclam_calibrate(args: argparse.Namespace) -> int:
    """Run ``relloc mrclam-calibrate``: each camera's residuals against the Vicon truth."""
    import dataclasses
    from relloc_ros.studies.mrclam import load_dataset
    from relloc_ros.studies.mrclam_calibration import (calibrate, drift_table, growth_table,
                                                       heading_drift, odometry_growth, table)
    config = EstimatorConfig.from_mapping(_mrclam_params(args))
    dataset = load_dataset(args.dataset)
    fits = calibrate(dataset, config)
    growth = odometry_growth(dataset, config)
    drift = heading_drift(dataset, config)
    if args.json:
        print(json.dumps({'cameras': [dataclasses.asdict(f) for f in fits],
                          'odometry': [dataclasses.asdict(g) for g in growth],
                          'heading_drift': dataclasses.asdict(drift)}, indent=2))
    else:
        print('cameras: range and bearing residuals against the truth, latency\n'
              + table(fits))
        print('\nodometry: dead-reckoning error over each horizon, as a white-noise density '
              '(the configured one in brackets)\n' + growth_table(growth))
        print('\nodometry heading drift against the angle turned\n' + drift_table(drift))
    return 0


def _mrclam_self_check_only(args: argparse.Namespace, dataset: Any,
                            configs: dict[str, EstimatorConfig], title: str) -> int:
    """``relloc mrclam-report`` on a dataset without ground truth: the self-check alone."""
    import time
    from relloc_ros.studies.mrclam_report import checks_markdown, run_checks, write_checks
    start = time.perf_counter()
    checks = run_checks(dataset, configs,
                        progress=_Progress('mrclam-report', sys.stderr.isatty()))
    print(f'# {title}: self-check\n\n{args.dataset}: no ground truth (RobotN_Groundtruth.dat);'
          " the estimator's self-check from its innovations alone.")
    print(checks_markdown(checks))
    print(f'{len(configs)} configuration(s) x 20 pairs in {time.perf_counter() - start:.1f} s')
    if args.out:
        files = write_checks(checks, args.out, f'{title}: self-check')
        print('wrote ' + ', '.join(str(f) for f in files))
    return 0


def cmd_mrclam_report(args: argparse.Namespace) -> int:
    """Run ``relloc mrclam-report``."""
    from relloc_ros.studies.mrclam import load_dataset
    from relloc_ros.studies.mrclam_report import agreement, markdown, run_report, write_report
    params = _mrclam_params(args)
    variants = MRCLAM_VARIANTS if args.all else {'default (mrclam.yaml)': {}}
    configs = {label: EstimatorConfig.from_mapping({**params, **change})
               for label, change in variants.items()}
    dataset = load_dataset(args.dataset)
    import time
    start = time.perf_counter()
    title = f'{Path(args.dataset).name}: relloc mrclam-report'
    if not dataset.has_ground_truth:
        if args.team:
            raise RellocError(f'{args.dataset}: no ground truth (RobotN_Groundtruth.dat): '
                              '--team has nothing to score against')
        return _mrclam_self_check_only(args, dataset, configs, title)
    report = run_report(dataset, configs,
                        progress=_Progress('mrclam-report', sys.stderr.isatty()))
    seconds = time.perf_counter() - start
    if args.team:
        from relloc_ros.eval.team_eval import TEAM_DEFAULTS
        from relloc_ros.studies.mrclam_report import run_team_report, team_markdown
        label = next(iter(configs))
        # the team's gate and restarts beside the file's (config/team.yaml's), unless set there
        team_config = configs[label].replace(**{k: v for k, v in TEAM_DEFAULTS.items()
                                                if k not in params})
        # the configured filter; the IEKF with the other range-bearing form (the EKF has one);
        # and the other filter
        team_configs = {label: team_config}
        if team_config.filter.value == 'iekf':
            form = 'converted' if team_config.range_bearing_form.value == 'direct' else 'direct'
            team_configs[f'{label}, {form} range-bearing'] = team_config.replace(
                range_bearing_form=form)
        other = 'ekf' if team_config.filter.value != 'ekf' else 'iekf'
        team_configs[f'{label}, {other}'] = team_config.replace(filter=other)
        start = time.perf_counter()
        progress = _Progress('mrclam-report --team', sys.stderr.isatty())
        team_reports = {}
        for k, (name, config) in enumerate(team_configs.items()):
            team_reports[name] = run_team_report(
                dataset, config, progress=lambda done, total, k=k: progress(
                    k * total + done, len(team_configs) * total))
        text = team_markdown(team_reports, report, label, f'{title} --team')
        print(text if args.full else '\n## '.join(text.split('\n## ')[:2]))
        print(f'team: 5 observers x {len(team_configs)} filters in '
              f'{time.perf_counter() - start:.1f} s; pairwise: 20 pairs in {seconds:.1f} s')
        if args.out:
            out = Path(args.out)
            out.mkdir(parents=True, exist_ok=True)
            (out / 'team_report.md').write_text(text)
            print(f'wrote {out / "team_report.md"}')
        return 0
    text = markdown(report, title)
    # Without --full, the title and the medians section (up to the per-pair tables).
    print(text if args.full else '\n## '.join(text.split('\n## ')[:2]))
    for label, checks in report.checks.items():
        agree, total = agreement(checks)
        print(f'self-check beside the NEES, {label}: the same verdict on {agree} of {total} '
              'pairs')
    print(f'{len(configs)} configuration(s) x 20 pairs in {seconds:.1f} s')
    if args.out:
        files = write_report(report, args.out, title)
        print('wrote ' + ', '.join(str(f) for f in files))
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    """Run ``relloc bench``."""
    from relloc_ros.bench.benchmarks import format_report, run_benchmarks

    def progress(name: str) -> None:
        if sys.stderr.isatty():
            print(f'relloc bench: {name} ...', file=sys.stderr, flush=True)
    report = run_benchmarks(args.only, smoke=args.smoke, progress=progress)
    print(json.dumps(report.as_dict(), indent=2) if args.json else format_report(report))
    return 0


def _axis_values(text: str) -> tuple[float, ...]:
    """Parse a grid axis: LO:HI:STEP (both ends included) or a comma-separated list."""
    try:
        if ':' in text:
            lo, hi, step = (float(v) for v in text.split(':'))
            if not step > 0.0 or hi < lo:
                raise ValueError
            n = int(math.floor((hi - lo) / step + 1e-9)) + 1
            return tuple(round(lo + k * step, 12) for k in range(n))
        return tuple(float(v) for v in text.split(','))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f'expected LO:HI:STEP or V1,V2,..., got {text!r}') \
            from err


def cmd_gains(args: argparse.Namespace) -> int:
    """Run ``relloc gains``: tabulate, write JSON and the C header, report size and accuracy."""
    import time

    import numpy as np

    from relloc_ros.dataio.paramsfile import node_parameters, without_ros_parameters
    from relloc_ros.filters import scheduled
    values = without_ros_parameters(node_parameters(args.params_file)) if args.params_file \
        else {}
    values.update(filter='iekf_scheduled', gain_table='')
    if args.model:
        values['measurement_model'] = args.model
    cfg = EstimatorConfig.from_mapping(values)
    axes = {name: getattr(args, attr) for name, attr in (
        ('vx', 'vx'), ('vy', 'vy'), ('w', 'w'), ('period', 'periods'), ('range', 'ranges'))
        if getattr(args, attr) is not None}
    start = time.perf_counter()
    table = scheduled.build(cfg, axes, args.odometry_period or scheduled.DEFAULT_ODOMETRY_PERIOD)
    seconds = time.perf_counter() - start
    out = Path(args.out)
    table.write(out)
    header = Path(args.header) if args.header else out.with_suffix('.h')
    header.write_text(table.c_header())
    errors = scheduled.interpolation_errors(table, np.random.default_rng(0))
    n = int(np.prod(table.shape))
    print(f'relloc gains: {cfg.measurement_model.value} sightings, process noise '
          f'{list(cfg.process_noise)}, sensor noise {list(table.sensor_noise)}, odometry period '
          f'{table.odometry_period:g} s')
    print('grid: ' + ' x '.join(f'{name} {len(a)} ({a[0]:g}..{a[-1]:g})'
                                for name, a in zip(scheduled.AXES, table.axes))
          + f' = {n} entries, {table.covered} with a steady state ({seconds:.1f} s)')
    print(f'wrote {out} ({out.stat().st_size / 1e6:.2f} MB) and {header} '
          f'({n * scheduled.HEADER_ENTRY * 4 / 1e3:.0f} kB of float32 entries)')
    if errors.size:
        print(f'interpolation error of the gain at {errors.size} cell centres (relative, '
              f'Frobenius): median {100 * np.median(errors):.2f}%, 95th percentile '
              f'{100 * np.percentile(errors, 95):.2f}%, max {100 * errors.max():.2f}%')
    if args.plot:
        from relloc_ros.eval.plots import plot_gain_table
        plot_gain_table(table, args.plot)
        print(f'wrote {args.plot}', file=sys.stderr)
    return 0


def cmd_topic(args: argparse.Namespace) -> int:
    """Run ``relloc topic list|echo|hz``; a topic, type or field that fails: exit code 1."""
    from relloc_ros.dataio.topictext import EchoFormat, parse_field, TopicError
    from relloc_ros.ros import topic
    try:
        if args.verb == 'list':
            return topic.topic_list(args.show_types, args.include_hidden_topics,
                                    args.spin_time, args.json)
        if args.verb == 'echo':
            fmt = EchoFormat(parse_field(args.field) if args.field is not None else (),
                             None if args.full_length else args.truncate_length,
                             args.no_arr, args.no_str, args.flow_style)
            return topic.topic_echo(args.topic_name, fmt, args.once, args.timeout,
                                    args.qos_reliability, args.qos_depth, args.json)
        return topic.topic_hz(args.topic_name, args.window, args.count, args.duration,
                              args.timeout, args.json)
    except TopicError as err:
        print(f'relloc topic {args.verb}: error: {err}', file=sys.stderr)
        return 1


TOPIC_EPILOGS = {
    'list': 'examples:\n  relloc topic list -t\n  relloc topic list --json',
    'echo': ('examples:\n  relloc topic echo --once relative_pose\n'
             '  relloc topic echo /relative_pose --field pose.pose.position\n'
             '  relloc topic echo /diagnostics --once --timeout 10 --json'),
    'hz': ('examples:\n  relloc topic hz /local/odom\n'
           '  relloc topic hz /local/odom --duration 5 --json'),
}


def _add_topic_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``relloc topic`` and its verbs, with ros2 topic's flag names."""
    from relloc_ros.dataio.topictext import (DEFAULT_SPIN_TIME_S, DEFAULT_TIMEOUT_S,
                                             DEFAULT_TRUNCATE_LENGTH, DEFAULT_WINDOW)
    raw = argparse.RawDescriptionHelpFormatter
    tp = sub.add_parser('topic', help='list, echo, hz of live topics, as ros2 topic prints them',
                        description='Inspect live topics over DDS without a ROS install, '
                        'laid out as ros2 topic lays it out.',
                        epilog='\n\n'.join(TOPIC_EPILOGS.values()), formatter_class=raw)
    verbs = tp.add_subparsers(dest='verb', required=True)
    tl = verbs.add_parser('list', help='the topics of the graph', epilog=TOPIC_EPILOGS['list'],
                          formatter_class=raw)
    tl.add_argument('-t', '--show-types', action='store_true',
                    help='additionally show the topic type')
    tl.add_argument('--include-hidden-topics', action='store_true',
                    help='consider hidden topics as well')
    tl.add_argument('--spin-time', type=_positive_float, default=DEFAULT_SPIN_TIME_S,
                    metavar='S', help=f'seconds to wait for discovery (default '
                    f'{DEFAULT_SPIN_TIME_S:g}: running nodes announce themselves every 3 s)')
    tl.add_argument('--json', action='store_true',
                    help='print one JSON array of {name, types}')

    te = verbs.add_parser('echo', help="print a topic's messages",
                          epilog=TOPIC_EPILOGS['echo'], formatter_class=raw)
    te.add_argument('topic_name', help="topic to listen to (e.g. '/relative_pose')")
    te.add_argument('--once', action='store_true',
                    help='print the first message received and then exit')
    te.add_argument('--field', metavar='F',
                    help="echo a selected field: '.' selects sub-fields, e.g. "
                    "'pose.pose.position'")
    te.add_argument('--full-length', '-f', action='store_true',
                    help='print all elements of arrays, bytes and strings (no truncation)')
    te.add_argument('--truncate-length', '-l', type=_positive_int,
                    default=DEFAULT_TRUNCATE_LENGTH, metavar='N',
                    help='cut arrays, bytes and strings after N elements with ... (default '
                    f'{DEFAULT_TRUNCATE_LENGTH})')
    te.add_argument('--no-arr', action='store_true', help="don't print array fields")
    te.add_argument('--no-str', action='store_true', help="don't print string fields")
    te.add_argument('--flow-style', action='store_true',
                    help='print sequences in flow style ([a, b])')
    te.add_argument('--qos-reliability', choices=('reliable', 'best_effort'),
                    help='reliability to subscribe with (default: compatible with the '
                    'publishers)')
    te.add_argument('--qos-depth', type=_positive_int, metavar='N',
                    help='queue depth to subscribe with (default 5)')
    te.add_argument('--timeout', type=_positive_float, metavar='S',
                    help=f'wait at most S s for the topic (default {DEFAULT_TIMEOUT_S:g}); '
                    'when given, stop after S s (with --once: exit 1 if no message came)')
    te.add_argument('--json', action='store_true',
                    help='print each message (or field) as one JSON line')

    th = verbs.add_parser('hz', help="print a topic's average rate about once a second",
                          epilog=TOPIC_EPILOGS['hz'], formatter_class=raw)
    th.add_argument('topic_name', help="topic to listen to (e.g. '/local/odom')")
    th.add_argument('--window', '-w', type=_positive_int, default=DEFAULT_WINDOW, metavar='N',
                    help=f'window size, in messages, of the statistics (default {DEFAULT_WINDOW})')
    th.add_argument('--count', type=_positive_int, metavar='N',
                    help='stop after N messages (and report them)')
    th.add_argument('--duration', type=_positive_float, metavar='S',
                    help='stop S seconds after the first message (and report them)')
    th.add_argument('--timeout', type=_positive_float, default=DEFAULT_TIMEOUT_S, metavar='S',
                    help=f'wait at most S s for the topic to appear (default '
                    f'{DEFAULT_TIMEOUT_S:g})')
    th.add_argument('--json', action='store_true', help='print each report as one JSON line')
    tp.set_defaults(func=cmd_topic)


def cmd_view(args: argparse.Namespace) -> int:
    """Run ``relloc view``: a Foxglove WebSocket server streaming the live estimates."""
    from relloc_ros.ros.view import format_summary, run_view

    def ready(url: str, estimate_topic: str, truth_topic: str) -> None:
        try:
            from relloc_ros.dataio.paths import share_file
            layout = f'; layout: {share_file("config/foxglove_layout.json")}'
        except FileNotFoundError:
            layout = ''
        print(f'relloc view: serving {url} (Foxglove WebSocket) from {estimate_topic} and '
              f'{truth_topic}, ROS_DOMAIN_ID {os.environ.get("ROS_DOMAIN_ID", "0")}{layout}; '
              'Ctrl-C to stop', file=sys.stderr, flush=True)
    summary = run_view(args.host, args.port, args.namespace, args.frame, args.duration,
                       on_ready=ready)
    print(format_summary(summary), file=sys.stderr)
    if args.json:
        print(json.dumps(summary, indent=2))
    return 0


def _port(text: str) -> int:
    value = int(text)
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f'must be 0 to 65535, got {value}')
    return value


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f'must be >= 1, got {value}')
    return value


def _non_negative_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value) or value < 0.0:
        raise argparse.ArgumentTypeError(f'must be a number >= 0, got {text}')
    return value


def _team_size(text: str) -> int:
    value = int(text)
    if not 2 <= value <= 64:
        raise argparse.ArgumentTypeError(f'a team of 2 to 64 robots, got {value}')
    return value


def _probability(text: str) -> float:
    value = float(text)
    if not 0.0 <= value < 1.0:
        raise argparse.ArgumentTypeError(f'must be in [0, 1), got {text}')
    return value


def _positive_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value) or value <= 0.0:
        raise argparse.ArgumentTypeError(f'must be a positive number, got {text}')
    return value


def _hypotheses(text: str) -> int:
    from relloc_ros.core.config import MAX_HEADING_HYPOTHESES
    value = _positive_int(text)
    if value > MAX_HEADING_HYPOTHESES:
        raise argparse.ArgumentTypeError(f'must be 1 to {MAX_HEADING_HYPOTHESES}, got {text}')
    return value


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser of ``relloc``."""
    parser = argparse.ArgumentParser(prog='relloc', description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest='command', required=True)

    demo = sub.add_parser('demo', help='live demo: simulator and estimator nodes over DDS')
    demo.add_argument('--filter', choices=('iekf', 'ekf'), default='iekf')
    demo.add_argument('--model', choices=('range_bearing', 'position'), default='range_bearing')
    demo.add_argument('--duration', type=_positive_float, default=30.0, help='seconds')
    demo.add_argument('--plot', metavar='FILE.png', default='relloc_demo.png')
    demo.add_argument('--domain-id', type=int, default=int(os.environ.get('ROS_DOMAIN_ID', 42)))
    demo.add_argument('--log-dir', default='log/demo', help='where the nodes write their logs')
    demo.add_argument('--json', action='store_true', help='print one JSON object')
    demo.add_argument('--team', type=int, metavar='N',
                      help='a team of N robots (sim_node team mode, one estimator per robot)')
    demo.set_defaults(func=cmd_demo)

    mc = sub.add_parser('mc', help='Monte Carlo study on simulated scenarios')
    mc.add_argument('--scenario', choices=SCENARIO_NAMES, default='permanent')
    mc.add_argument('--model', choices=('position', 'range_bearing'), default='position')
    mc.add_argument('--runs', type=_positive_int, default=100)
    mc.add_argument('--init', choices=('random', 'truth', 'sighting'), default='random',
                    help='random: truth plus a draw from initial_covariance (default)')
    mc.add_argument('--filter', nargs='+', default=['all'], choices=['all', *MC_FILTERS])
    mc.add_argument('--duration', type=_positive_float, default=30.0, help='seconds')
    mc.add_argument('--odom-rate', type=_positive_float, default=100.0, help='Hz')
    mc.add_argument('--sighting-rate', type=_positive_float, default=20.0, help='Hz')
    mc.add_argument('--seed', type=int, default=0)
    mc.add_argument('--json', action='store_true', help='print one JSON object')
    mc.add_argument('--plot', metavar='FILE.png', help="the paper's Fig. 3 and 4 for run 0")
    mc.add_argument('--gain-table', metavar='TABLE',
                    help='iekf-scheduled: this table (default: one built for the study)')
    mc.add_argument('--heading-hypotheses', type=_hypotheses, default=1, metavar='K',
                    help='also run each filter with a bank of K heading hypotheses '
                         '(heading_hypotheses), beside it as "FILTER xK"')
    mc.add_argument('--initial-heading-variance', type=_positive_float, metavar='RAD2',
                    help='the start heading variance (rad^2; initial_covariance[3] and '
                         'init_heading_variance; 3.29 = pi^2/3 is a uniform heading)')
    mc.add_argument('--start-figures', action='store_true',
                    help="also each filter's heading RMSE over the first 10 s and time to "
                         'converge (always with --heading-hypotheses; they cost a pass over '
                         'every run)')
    mc.set_defaults(func=cmd_mc)

    rs = sub.add_parser(
        'record-sim', help='write a bag from the simulator (no DDS)',
        description='Write a pair bag (the contract topics) or, with --team N, a team bag '
        '(/robotR/odom, /robotR/sightings/robotS, /ground_truth/robotL/robotT) straight from '
        'the simulator, deterministic for a seed.')
    rs.add_argument('out', help='bag directory to create')
    rs.add_argument('--team', type=_team_size, metavar='N',
                    help='a team bag of N robots robot1..robotN (sim/team.py)')
    rs.add_argument('--scenario', choices=SCENARIO_NAMES,
                    help='pair bags: the trajectory (default permanent)')
    rs.add_argument('--duration', type=_positive_float, default=30.0, help='seconds')
    rs.add_argument('--odom-rate', type=_positive_float,
                    help='Hz (default 100; with --team 50, also the integration grid)')
    rs.add_argument('--sighting-rate', type=_positive_float,
                    help='Hz (default 20; with --team 5, a divisor of the odometry rate)')
    rs.add_argument('--seed', type=int, default=0)
    rs.add_argument('--start', type=float, default=1000.0,
                    help='stamp of the first message (s since the epoch of the bag clock)')
    rs.add_argument('--local-odom-noise', type=float, nargs=4, metavar='VAR',
                    help='pair bags: per-sample twist variances vx vy vz wz (default 0)')
    rs.add_argument('--target-odom-noise', type=float, nargs=4, metavar='VAR')
    rs.add_argument('--truth-rate', type=_positive_float,
                    help='--team: ground truth rate, Hz, a divisor of the odometry rate '
                    '(default: the odometry rate, at most 50)')
    rs.add_argument('--field-of-view', type=_positive_float, metavar='DEG',
                    help='--team: full horizontal angle of each sensor (default 120)')
    rs.add_argument('--max-range', type=_positive_float, metavar='M',
                    help='--team: farthest sighting (default 6 m)')
    rs.add_argument('--miss-probability', type=_probability, metavar='P',
                    help='--team: chance a visible robot is not sighted (default 0.2)')
    rs.add_argument('--process-noise', type=float, nargs=4, metavar='Q',
                    help="--team: noise density of every robot's true twist about its "
                    'odometry (vx, vy, vz, wz; default 5e-3 1e-5 1e-5 2e-2)')
    rs.set_defaults(func=cmd_record_sim)

    ev = sub.add_parser(
        'eval', help='run the filters offline over a bag and score them',
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='examples:\n'
        '  relloc eval bags/permanent --skip 5          score from 5 s on\n'
        '  relloc eval bags/permanent --export out/     then: evo_ape tum out/iekf.truth.tum '
        'out/iekf.tum\n'
        '  relloc eval live_bag --estimate-topic /relative_pose --plot live.png')
    ev.add_argument('bags', nargs='+', metavar='BAG',
                    help='one or more bags, each scored on its own (start-up paid once)')
    ev.add_argument('--filter', choices=('all', 'configured', *EVAL_FILTERS), default='all',
                    help="all: iekf and ekf; configured: the params file's filter")
    ev.add_argument('--params-file', metavar='YAML',
                    help='estimator parameters, as the node takes them')
    ev.add_argument('--estimate-topic', metavar='TOPIC',
                    help='score an estimator output recorded in the bag instead')
    ev.add_argument('--json', action='store_true',
                    help='print one JSON object (several bags: one per line)')
    ev.add_argument('--plot', metavar='PNG',
                    help="the paper's Fig. 2, 3 and 4 (several bags: PNG_BAGNAME.png each); "
                    'with --estimate-topic the recorded estimates against the truth')
    ev.add_argument('--skip', type=_non_negative_float, default=0.0, metavar='S',
                    help="score only from S seconds after the bag's first message (leave the "
                    'convergence out; default 0)')
    ev.add_argument('--until', type=_positive_float, metavar='S',
                    help="score only up to S seconds after the bag's first message")
    ev.add_argument('--export', metavar='DIR',
                    help='write per filter LABEL.tum, LABEL.truth.tum (TUM trajectories, for '
                    'evo) and LABEL.csv (with the 4x4 covariance) of the scored estimates '
                    '(several bags: DIR/BAGNAME/)')
    ev.set_defaults(func=cmd_eval)

    wu = sub.add_parser('warm-up', help='compile the numba kernels into their cache (once, '
                        'after an install)')
    wu.set_defaults(func=cmd_warm_up)

    pl = sub.add_parser('play', help="publish a bag's messages with their timing, and /clock")
    pl.add_argument('bag')
    pl.add_argument('--rate', type=_positive_float, default=1.0)
    pl.add_argument('--loop', action='store_true')
    pl.add_argument('--start-offset', type=float, default=0.0, metavar='S',
                    help='start S seconds into the bag')
    pl.add_argument('--topics', nargs='+', metavar='TOPIC', help='only these topics')
    pl.add_argument('--no-clock', action='store_true', help='do not publish /clock')
    pl.add_argument('--delay', type=float, default=0.0, metavar='S',
                    help='wait S seconds before playing (for discovery)')
    pl.add_argument('--wait-for', metavar='TOPIC',
                    help='wait (up to 30 s) until TOPIC has a subscriber before playing')
    pl.add_argument('--quiet', action='store_true', help='no progress line')
    pl.set_defaults(func=cmd_play)

    rec = sub.add_parser('record', help='record live topics into a bag')
    rec.add_argument('out', help='bag directory to create')
    rec.add_argument('--topics', nargs='+', metavar='TOPIC', required=True)
    rec.add_argument('--duration', type=_positive_float, metavar='S',
                     help='stop after S seconds (default: until Ctrl-C)')
    rec.add_argument('--use-sim-time', action='store_true',
                     help='log times from /clock instead of the system clock')
    rec.add_argument('--quiet', action='store_true')
    rec.set_defaults(func=cmd_record)

    mr = sub.add_parser('mrclam', help='convert an MRCLAM robot pair (or the team) into a bag')
    mr.add_argument('dataset', help='an MRCLAM_DatasetN directory')
    mr.add_argument('out', help='bag directory to create')
    mr.add_argument('--observer', type=int, help='local robot (1-5)')
    mr.add_argument('--target', type=int, help='target robot (1-5)')
    mr.add_argument('--team', action='store_true',
                    help='every robot, robot1..robot5, in the team topics (/robotR/odom, '
                    '/robotR/sightings/robotS, /ground_truth/robotL/robotT)')
    mr.set_defaults(func=cmd_mrclam)

    mrr = sub.add_parser('mrclam-report', help='all 20 ordered pairs through the filters')
    mrr.add_argument('dataset', help='an MRCLAM_DatasetN directory (without ground truth: the '
                     'self-check alone)')
    mrr.add_argument('--out', metavar='DIR', help='write report.md, report.csv and plots')
    mrr.add_argument('--params-file', metavar='YAML', help='default: config/mrclam.yaml')
    mrr.add_argument('--all', action='store_true',
                     help='also the variants worth comparing (reciprocal off, direct, ekf, ...)')
    mrr.add_argument('--full', action='store_true', help='print the per-pair tables too')
    mrr.add_argument('--team', action='store_true',
                     help='also each robot as observer of all its teammates in one joint '
                     'filter, every sighting of the team (team mode), beside the pairwise')
    mrr.set_defaults(func=cmd_mrclam_report)

    mrc = sub.add_parser('mrclam-calibrate',
                         help="each robot's camera and odometry against the Vicon truth")
    mrc.add_argument('dataset', help='an MRCLAM_DatasetN directory with ground truth')
    mrc.add_argument('--params-file', metavar='YAML',
                     help='its range_correction is applied first; default: config/mrclam.yaml')
    mrc.add_argument('--json', action='store_true', help='the fits as JSON')
    mrc.set_defaults(func=cmd_mrclam_calibrate)

    ga = sub.add_parser('gains', help="the scheduled observer's table of steady-state gains")
    ga.add_argument('--out', metavar='TABLE', required=True,
                    help='JSON table to write (and TABLE with .h: the C header)')
    ga.add_argument('--params-file', metavar='YAML',
                    help="the estimator's parameters (noise, model), as the node takes them")
    ga.add_argument('--model', choices=('position', 'range_bearing'),
                    help="sighting model (default: the params file's, else range_bearing)")
    for axis, unit in (('vx', 'm/s'), ('vy', 'm/s'), ('w', 'rad/s'), ('periods', 's'),
                       ('ranges', 'm')):
        ga.add_argument(f'--{axis}', metavar='SPEC', type=_axis_values,
                        help=f'{axis} grid ({unit}): LO:HI:STEP or V1,V2,... (a negative '
                        f'first value as --{axis}=-1:1:0.1)')
    ga.add_argument('--odometry-period', type=_positive_float, metavar='S',
                    help='prediction step between sightings (default 0.01 s)')
    ga.add_argument('--header', metavar='FILE.h', help='C header path (default TABLE.h)')
    ga.add_argument('--plot', metavar='FILE.png', help='the gains against w for a few speeds')
    ga.set_defaults(func=cmd_gains)

    from relloc_ros.bench.benchmarks import BENCHMARK_NAMES
    be = sub.add_parser('bench', help='performance benchmarks against side-by-side baselines')
    be.add_argument('--smoke', action='store_true',
                    help='tiny inputs, only to check that the benchmarks run')
    be.add_argument('--json', action='store_true', help='print one JSON object')
    be.add_argument('--only', nargs='+', choices=BENCHMARK_NAMES, metavar='NAME',
                    help='run only these: ' + ', '.join(BENCHMARK_NAMES))
    be.set_defaults(func=cmd_bench)

    _add_topic_parser(sub)
    vi = sub.add_parser(
        'view', help='live view in Foxglove: estimates, ellipses, truth, errors',
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description='Serve a Foxglove WebSocket server streaming relative_pose (and\n'
        'ground_truth/relative_pose when published) in the local frame: the estimate, its\n'
        '2-sigma ellipse, the truth and the errors. In the Foxglove app: Open connection,\n'
        'Foxglove WebSocket, the URL printed; then import config/foxglove_layout.json.',
        epilog='example:\n  relloc play bags/permanent &\n  estimator_node --ros-args -p '
        'use_sim_time:=true &\n  relloc view --port 8765\n'
        'under a namespace: relloc view --namespace /robot1 --port 8766')
    vi.add_argument('--host', default='127.0.0.1', help='address to listen on (default '
                    '127.0.0.1: this machine only)')
    vi.add_argument('--port', type=_port, default=8765, help='WebSocket port (default 8765; 0: '
                    'any free port)')
    vi.add_argument('--namespace', default='', metavar='NS',
                    help='namespace of the topics, e.g. /robot1 (default: the root)')
    vi.add_argument('--frame', default='base_link',
                    help='frame of messages with an empty frame_id (default base_link)')
    vi.add_argument('--duration', type=_positive_float, metavar='S',
                    help='stop after S seconds (default: until Ctrl-C)')
    vi.add_argument('--json', action='store_true',
                    help='at the end, print one JSON object: messages and rate per channel')
    vi.set_defaults(func=cmd_view)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``relloc``; returns the exit code."""
    args = build_parser().parse_args(argv)
    try:
        code: int = args.func(args)
    except RellocError as err:
        print(f'relloc {args.command}: error: {err}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # output piped into head and the like
        sys.stderr.close()
        return 0
    return code


if __name__ == '__main__':
    sys.exit(main())
