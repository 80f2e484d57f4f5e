"""Cycles in the path language (issue 19): [[step]] with repeat = N and its own [[step.step]] tables."""
from __future__ import annotations

import numpy as np
import pytest

from symgran.paths import Constant, Path, PathSpecError, Ramp, Repeat, Step, parse_path, run_path
from symgran.paths.positions import Positions

G0 = 0.758618


def _reversals(n_cycles, until="", samples=""):
    return f"""
title = "shear reversals"
samples = {2 * n_cycles}

[initial]
state = "table5_mirrored"

[[step]]
label = "cycles"
repeat = {n_cycles}
{until}
{samples}
  [[step.step]]
  label = "forward"
  duration = 0.05
  L12 = {G0}
  [[step.step]]
  label = "back"
  duration = 0.05
  L12 = {-G0}
"""


def _written_out(n_cycles):
    out = [f'title = "shear reversals"\nsamples = {2 * n_cycles}\n\n[initial]\nstate = "table5_mirrored"\n']
    for _ in range(n_cycles):
        out.append(f'[[step]]\nlabel = "forward"\nduration = 0.05\nL12 = {G0}\n')
        out.append(f'[[step]]\nlabel = "back"\nduration = 0.05\nL12 = {-G0}\n')
    return "\n".join(out)


def _csv_without(path, column):
    lines = path.read_text().splitlines()
    k = lines[0].split(",").index(column)
    return [",".join(f for j, f in enumerate(line.split(",")) if j != k) for line in lines]


@pytest.mark.slow
def test_a_thousand_cycles_are_the_written_out_path_to_the_byte(model, tmp_path):
    """The same bytes in every column but `cycle`, which the written-out path does not have (0)."""
    repeated = run_path(parse_path(_reversals(1000), "repeated.toml"), model=model).trajectory
    written = run_path(parse_path(_written_out(1000), "written.toml"), model=model).trajectory
    repeated.write_csv(tmp_path / "repeated.csv")
    written.write_csv(tmp_path / "written.csv")
    assert _csv_without(tmp_path / "repeated.csv", "cycle") == _csv_without(tmp_path / "written.csv", "cycle")
    cycle = repeated.columns["cycle"]
    assert cycle[0] == 0 and cycle[1] == 1 and cycle[-1] == 1000 and np.all(np.diff(cycle) >= 0)
    assert np.all(written.columns["cycle"] == 0)
    assert repeated.columns["step"][-1] == 2000          # steps numbered in the order they ran


def test_steps_of_a_repeat_and_their_written_out_copies_agree(model):
    body = [Step(0.05, L={"L12": Constant(G0)}, label="forward"), Step(0.05, L={"L12": Constant(-G0)}, label="back")]
    repeated = Path(steps=[Repeat(20, body, label="cycles")], initial={"state": "table5_mirrored"}, samples=80)
    written = Path(steps=[Step(0.05, L={"L12": Constant(G0 if k % 2 == 0 else -G0)}) for k in range(40)],
                   initial={"state": "table5_mirrored"}, samples=80)
    a, b = run_path(repeated, model=model).trajectory, run_path(written, model=model).trajectory
    assert np.array_equal(a.t, b.t) and np.array_equal(a.x, b.x) and np.array_equal(a.L, b.L)
    assert np.array_equal(a.columns["step"], b.columns["step"])
    assert a.columns["cycle"][-1] == 20 and set(np.unique(a.columns["cycle"])) == set(range(21))


def test_steady_cycle_ends_the_repetition_where_the_written_out_path_would(model):
    r = run_path(parse_path(_reversals(500, until="until = {steady_cycle = 1e-9}")), model=model)
    tr = r.trajectory
    k = int(tr.columns["cycle"][-1])
    assert 1 < k < 500 and r.notes == []
    ends = [tr.x[np.flatnonzero(tr.columns["cycle"] == c)[-1]] for c in (k - 1, k)]
    assert np.max(np.abs(ends[1] - ends[0])) <= 1e-9
    before = [tr.x[np.flatnonzero(tr.columns["cycle"] == c)[-1]] for c in (k - 2, k - 1)] if k > 2 else None
    if before is not None:                                # the cycle before did not yet meet it
        assert np.max(np.abs(before[1] - before[0])) > 1e-9
    written = run_path(parse_path(_written_out(k)), model=model).trajectory
    assert np.array_equal(written.x, tr.x) and np.array_equal(written.t, tr.t)


def test_a_quantity_reached_at_a_cycle_end_ends_the_repetition(model):
    """Compaction cycles until phi_s has reached a value: the repetition stops after that cycle."""
    body = [Step(0.5, L={"J": Ramp(1.0, 0.99)}), Step(0.5, L={"J": Ramp(0.99, 1.0)})]
    with pytest.raises(PathSpecError, match=r"step 1 of step 1 \(squeeze\), cycle 2: J\(t\) = 1.0 at the step "
                                            r"start .*must continue the path"):
        run_path(Path(steps=[Repeat(3, [body[0]], label="squeeze")], initial={"phi_s": 0.6}), model=model)
    tr = run_path(Path(steps=[Repeat(50, body, until={"phi_s": 0.6012})], initial={"phi_s": 0.6}, samples=400),
                  model=model).trajectory
    cycles = tr.columns["cycle"]
    last = int(cycles[-1])
    assert 1 <= last < 50
    end_of = {c: tr.x[np.flatnonzero(cycles == c)[-1], 7] for c in range(1, last + 1)}
    assert end_of[last] >= 0.6012 and all(end_of[c] < 0.6012 for c in range(1, last))


def test_ramp_cycles_build_their_integrators_once(model):
    """A step that reads only the time since it started is the same in every cycle."""
    def ramps():
        return [Step(0.05, L={"L12": Ramp(-G0, G0)}), Step(0.05, L={"L12": Ramp(G0, -G0)})]
    model.built_steps.clear()
    run_path(Path(steps=[Repeat(3, ramps())], initial={"state": "table5_mirrored"}, samples=60), model=model)
    after_three = len(model.built_steps)
    model.built_steps.clear()
    body = ramps()
    tr = run_path(Path(steps=[Repeat(30, body)], initial={"state": "table5_mirrored"}, samples=600),
                  model=model).trajectory
    assert len(model.built_steps) == after_three <= 2      # one structure per sub-step, whatever the cycles
    assert tr.columns["L12"][-1] == pytest.approx(-G0)
    # and found by object in every later cycle, without writing the ODE again: one sub-step per step,
    # whose label is the step's place without the cycle it was first run in
    for k, step in enumerate(body):
        (sub,) = step.sub_steps.values()
        assert len(sub.built) == 1 and sub.label == f"step {k + 1} of step 1"


def test_a_long_cyclic_path_does_not_add_up_the_tensors_det_defect(model):
    """Each step leaves a det B̄e - 1 of its tolerance's order; 150 cycles at rtol 1e-7 add up past
    the 1e-8 the run checks (at cycle 97) unless each step starts from the unimodular part."""
    tr = run_path(parse_path("rtol = 1e-7\natol = 1e-9\n" + _reversals(150)), model=model).trajectory
    defect = model.layout.det_defect(tr.x)
    assert np.abs(defect).max() < 5e-9 and tr.columns["cycle"][-1] == 150


def test_the_unimodular_part_leaves_all_but_the_tensor_alone(model):
    x = np.array([0.99, 1.0001, 1.0, 1.0, 0.006, 0.002, -0.001, 0.6, 1.02, 0.3])
    y = model.layout.unimodular(x)
    assert abs(model.layout.det_defect(y[:model.n_x])[0]) < 1e-15
    assert np.array_equal(np.delete(y, model.layout.tensor_slice), np.delete(x, model.layout.tensor_slice))
    assert np.allclose(y[model.layout.tensor_slice] / x[model.layout.tensor_slice], y[1] / x[1])


def test_nested_repeats_and_their_cycle_columns(model):
    text = """
[initial]
state = "table5_mirrored"
[[step]]
label = "outer"
repeat = 2
  [[step.step]]
  duration = 0.1
  L12 = 0.0
  [[step.step]]
  label = "inner"
  repeat = 3
    [[step.step.step]]
    duration = 0.05
    L12 = 0.758618
"""
    tr = run_path(parse_path(text), model=model).trajectory
    assert tr.columns["cycle"][-1] == 2 and tr.columns["inner_cycle"][-1] == 3
    assert tr.columns["step"][-1] == 8                  # 2 x (1 + 3) steps
    assert "inner_cycle" in tr.extra_columns
    too_deep = text.replace('    [[step.step.step]]\n    duration = 0.05\n    L12 = 0.758618\n',
                            '    [[step.step.step]]\n    repeat = 2\n      [[step.step.step.step]]\n'
                            '      duration = 0.05\n')
    with pytest.raises(PathSpecError, match=r"path.toml:13: step 1 of step 2 \(inner\) of step 1 \(outer\): "
                                            r"repeats nest only 1 level deep"):
        parse_path(too_deep, "path.toml")


def test_errors_in_a_repeat_name_the_line_the_step_and_the_repeat(model):
    text = _reversals(3).replace('  label = "back"\n  duration = 0.05\n', '  label = "back"\n  duration = 0.05\n'
                                                                       '  L99 = 1.0\n')
    with pytest.raises(PathSpecError, match=r"p.toml:20: step 2 \(back\) of step 1 \(cycles\): unknown key 'L99'"):
        parse_path(text, "p.toml")
    for bad, message in (("repeat = 0", "repeat must be an integer >= 1"), ('repeat = "3"', "repeat must be an "),
                         ("repeat = true", "repeat must be an integer"),):
        with pytest.raises(PathSpecError, match=rf"p.toml:10: step 1 \(cycles\): {message}"):
            parse_path(_reversals(3).replace("repeat = 3", bad), "p.toml")
    with pytest.raises(PathSpecError, match=r"until.steady_cycle is a tolerance > 0"):
        parse_path(_reversals(3, until="until = {steady_cycle = -1.0}"))
    with pytest.raises(PathSpecError, match=r"until.steady_cycle.p: not a state of model 'granular'"):
        run_path(parse_path(_reversals(3, until="until = {steady_cycle = {p = 1.0}}")), model=model)
    with pytest.raises(PathSpecError, match=r"samples per cycle must be at least the number of steps"):
        parse_path(_reversals(3, samples="samples = 1"))
    with pytest.raises(PathSpecError, match=r"needs repeat = <number of cycles> and at least one step"):
        parse_path('[initial]\nstate = "table5"\n[[step]]\nrepeat = 2\n')


def test_line_numbers_come_from_one_pass_and_name_a_far_step():
    """The 4,000th step of a written-out file is named with its own line."""
    text = _written_out(2500)
    lines = text.splitlines()
    k = [i for i, s in enumerate(lines) if s == "[[step]]"][3999]
    lines.insert(k + 3, "L99 = 2.0")
    with pytest.raises(PathSpecError, match=rf"w.toml:{k + 4}: step 4000 \(back\): unknown key 'L99'"):
        parse_path("\n".join(lines), "w.toml")
    positions = Positions(lines)
    assert positions.step_line((3999,)) == k + 1 and positions.step_line((3999,), "L99") == k + 4
    assert positions.section_line("initial", "state") == 5 and positions.section_line("nope") is None


def test_samples_per_step_and_per_cycle_bound_the_rows(model):
    per_cycle = run_path(parse_path(_reversals(40, samples="samples = 2")), model=model).trajectory
    assert len(per_cycle.t) == 1 + 40 * 2                 # the start, then one row at each step's end
    assert per_cycle.t[-1] == pytest.approx(40 * 0.1)
    per_step = run_path(Path(steps=[Step(1.0, L={"L12": Constant(G0)}, samples=5),
                                    Step(1.0, L={"L12": Constant(0.0)})], samples=20), model=model).trajectory
    assert len(per_step.t) == 1 + 5 + 10
    with pytest.raises(PathSpecError, match="samples must be an integer >= 1; got 0"):
        Path(steps=[Step(1.0, samples=0)]).validate()


def test_a_python_repeat_is_the_toml_one(model):
    body = [Step(0.05, L={"L12": Constant(G0)}, label="forward"), Step(0.05, L={"L12": Constant(-G0)}, label="back")]
    py = run_path(Path(steps=[Repeat(5, body, label="cycles")], initial={"state": "table5_mirrored"}, samples=10),
                  model=model).trajectory
    toml = run_path(parse_path(_reversals(5)), model=model).trajectory
    assert np.array_equal(py.x, toml.x) and np.array_equal(py.columns["cycle"], toml.columns["cycle"])
    with pytest.raises(PathSpecError, match="a repeat holds Step or Repeat objects"):
        Path(steps=[Repeat(2, [object()])]).validate()


def test_an_inner_repeat_keeps_the_output_density_of_the_outer_one(model):
    inner = Repeat(4, [Step(0.05, L={"L12": Constant(G0)})])
    outer = Repeat(3, [Step(0.2, L={"L12": Constant(0.0)}), inner], samples=8)     # 8 per 0.4-s cycle
    tr = run_path(Path(steps=[outer], initial={"state": "table5_mirrored"}, samples=1000), model=model).trajectory
    assert len(tr.t) == 1 + 3 * (4 + 4 * 1)           # 0.2 s -> 4 outputs, each 0.05 s -> 1
