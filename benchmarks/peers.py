"""The peers of case 1, each built from the same blocks' generated numeric functions.

Every peer takes the System of :func:`cosim.duct.scenarios.duct_cleaning` and uses, for each of its
blocks, ``block.compiled.f`` (state derivatives) and ``block.compiled.g`` (outputs), the
functions SymPy generated from the block's one symbolic source, with the block's current
parameters (``block.parameter_args``). So all peers integrate the same equations; they differ
only in how they wire and integrate them, each the way its documentation recommends:

* python-control: one ``control.nlsys`` per block, ``control.interconnect`` (signals connected
  by name), ``control.input_output_response`` (scipy ``solve_ivp`` inside); or one ``nlsys``
  for the whole loop, its update function the loop's right-hand side (``run_control_fused``);
* scipy: ``solve_ivp`` on a plain Python right-hand side evaluating the blocks in order;
* PathSim: ``DynamicalSystem`` blocks (stateful) and ``DynamicalFunction`` blocks (stateless)
  from its block library, ``Connection``s, ``Scope``, fixed-step ``RK4``.

Each returns (time [s], data) with data[:, j] the j-th recorded scalar signal.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from cosim.component import BlockComponent

#: tolerances of the adaptive peers (python-control and scipy): at 1e-6 or 1e-8 RK45 steps
#: over the brush's switching and misses the reference by 5e-5 m; at 1e-10 it agrees to
#: about ten times the reference's own RK4 step error (docs/benchmarks.md).
RTOL, ATOL = 1e-10, 1e-12


@dataclass
class Node:
    name: str
    comp: BlockComponent
    f: object
    g: object
    p: tuple
    nx: int
    nu: int
    ny: int
    x0: np.ndarray
    #: (source node index, source slice, target slice): u[dst] = y_src[src]
    links: list


class Counter:
    """Wraps a derivative function and counts its calls (right-hand-side evaluations)."""

    def __init__(self, fn):
        self.fn, self.calls = fn, 0

    def __call__(self, *args):
        self.calls += 1
        return self.fn(*args)


def count_first_rhs(nodes: list[Node]) -> Counter:
    """Count the evaluations of the first stateful block's derivatives (once per RHS call)."""
    nd = next(nd for nd in nodes if nd.nx)
    nd.f = Counter(nd.f)
    return nd.f


def nodes_in_order(system) -> list[Node]:
    """The blocks ordered so that each one's full output function can be evaluated once, after
    every block whose outputs feed one of the direct-feedthrough inputs of its *connected*
    outputs (an unconnected diagnostic output, such as the platform's traction use, may lag a
    stage: nothing reads it during the integration)."""
    comps = system.components
    for c in comps.values():
        if not isinstance(c, BlockComponent):
            raise TypeError(f"peers need native blocks; {c.name} is not one")
    for con in system.connections:
        if con.factor * con.gain != 1.0 or con.offset != 0.0:
            raise ValueError("peers here wire with unit gain and no offset only")
    needs = {n: set() for n in comps}
    read = {(con.source_ref.component, con.source_ref.port) for con in system.connections}
    for con in system.connections:
        dst = comps[con.target_ref.component]
        ft_inputs = set().union(set(), *(deps for out, deps in dst.block.feedthrough.items()
                                         if (dst.name, out) in read))
        if con.target_ref.port in ft_inputs:
            needs[con.target_ref.component].add(con.source_ref.component)
    order, done = [], set()
    while len(order) < len(comps):
        ready = [n for n in comps if n not in done and needs[n] <= done]
        if not ready:
            raise ValueError("block-level algebraic loop: no evaluation order for the peers")
        for n in ready:
            order.append(n)
            done.add(n)
    index = {n: i for i, n in enumerate(order)}
    nodes = []
    for n in order:
        comp = comps[n]
        b = comp.block
        links = [(index[con.source_ref.component], con.source_ref.slice, con.target_ref.slice)
                 for con in system.connections if con.target_ref.component == n]
        nodes.append(Node(n, comp, b.compiled.f, b.compiled.g, b.parameter_args, b.n_states,
                          b.n_inputs, b.n_outputs, b.initial_state(), links))
    if system.fixed_inputs:
        raise ValueError("peers here support systems without fixed inputs")
    return nodes


def signal_index(nodes: list[Node], record: list[str]) -> list[tuple[int, int]]:
    """(node index, scalar output index) of every recorded element ('comp.port' or element)."""
    out = []
    for ref in record:
        cname, _, var = ref.partition(".")
        i = next(k for k, nd in enumerate(nodes) if nd.name == cname)
        comp = nodes[i].comp
        base = var.split("[")[0]
        sl = comp.output_slices[base]
        for k, elem in enumerate(comp.outputs[base].elements):
            if var in (base, elem):
                out.append((i, sl.start + k))
    return out


# -- scipy: solve_ivp on a plain Python right-hand side ----------------------------------------
class PlainRHS:
    """dX/dt of the whole loop in plain Python: outputs block by block, then derivatives."""

    def __init__(self, system):
        self.nodes = nodes_in_order(system)
        self.offsets = np.cumsum([0] + [nd.nx for nd in self.nodes]).tolist()
        self.x0 = np.concatenate([nd.x0 for nd in self.nodes])

    def outputs(self, t, X):
        X = list(X)
        ys, us = [], []
        for k, (nd, a, b) in enumerate(zip(self.nodes, self.offsets, self.offsets[1:])):
            u = [0.0] * nd.nu  # inputs from later blocks do not reach this block's outputs
            for src, s_sl, d_sl in nd.links:
                if src < k:
                    u[d_sl] = ys[src][s_sl]
            us.append(u)
            ys.append(nd.g(t, X[a:b], u, nd.p))
        for k, nd in enumerate(self.nodes):  # complete inputs for the derivatives
            for src, s_sl, d_sl in nd.links:
                if src >= k:
                    us[k][d_sl] = ys[src][s_sl]
        return ys, us

    def __call__(self, t, X):
        ys, us = self.outputs(t, X)
        X = list(X)
        dX = []
        for nd, u, a, b in zip(self.nodes, us, self.offsets, self.offsets[1:]):
            if nd.nx:
                dX.extend(nd.f(t, X[a:b], u, nd.p))
        return dX


def run_scipy(system, record, stop, output_interval, rtol=RTOL, atol=ATOL):
    from scipy.integrate import solve_ivp
    rhs = PlainRHS(system)
    t_eval = np.linspace(0.0, stop, int(round(stop / output_interval)) + 1)
    sol = solve_ivp(rhs, (0.0, stop), rhs.x0, method="RK45", t_eval=t_eval, rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(f"solve_ivp: {sol.message}")
    where = signal_index(rhs.nodes, record)
    data = np.empty((len(sol.t), len(where)))
    for k, t in enumerate(sol.t):  # the recorded outputs at the output points
        ys, _ = rhs.outputs(t, sol.y[:, k])
        data[k] = [ys[i][j] for i, j in where]
    return sol.t, data, dict(nfev=sol.nfev)


# -- python-control -----------------------------------------------------------------------------
def _clean(name: str) -> str:
    return re.sub(r"\W", "_", name)


def control_system(system, count=False):
    """The loop as control.nlsys blocks joined by control.interconnect (signals by name)."""
    import control
    nodes = nodes_in_order(system)
    if count:
        nodes[0].counter = count_first_rhs(nodes)
    out_names = []
    for nd in nodes:
        elems = [e for port in nd.comp.block.equations.outputs for e in port.elements]
        out_names.append([_clean(f"{nd.name}.{e}") for e in elems])
    syslist = []
    for nd, outs in zip(nodes, out_names):
        ins = [None] * nd.nu
        for src, s_sl, d_sl in nd.links:
            ins[d_sl] = out_names[src][s_sl]
        f, g, p = nd.f, nd.g, nd.p
        states = [_clean(f"{nd.name}.{s}") for s in nd.comp.state_names]
        kw = dict(inputs=ins, outputs=outs, name=nd.name, dt=0)
        if nd.nx:
            sys_ = control.nlsys(lambda t, x, u, params, f=f, p=p: f(t, x, u, p),
                                 lambda t, x, u, params, g=g, p=p: g(t, x, u, p),
                                 states=states, **kw)
        else:
            sys_ = control.nlsys(None, lambda t, x, u, params, g=g, p=p: g(t, [], u, p), **kw)
        syslist.append(sys_)
    return control, nodes, syslist, out_names


def run_control(system, record, stop, output_interval, rtol=RTOL, atol=ATOL):
    control, nodes, syslist, out_names = control_system(system, count=True)
    counter = nodes[0].counter
    where = signal_index(nodes, record)
    outlist = [out_names[i][j] for i, j in where]
    loop = control.interconnect(syslist, inplist=[], outlist=outlist, check_unused=False,
                                name="loop")
    T = np.linspace(0.0, stop, int(round(stop / output_interval)) + 1)
    X0 = np.concatenate([nd.x0 for nd in nodes])
    resp = control.input_output_response(loop, T, 0, X0, solve_ivp_method="RK45",
                                         solve_ivp_kwargs=dict(rtol=rtol, atol=atol))
    return resp.time, np.asarray(resp.outputs).reshape(len(outlist), -1).T, dict(nfev=counter.calls)


class LoopRHS(PlainRHS):
    """:class:`PlainRHS` evaluating, per block, only the outputs that something reads: a
    connection (in the right-hand side) or, in :meth:`recorded`, the record too (each block's
    generated output function restricted to them, ``block.output_function``, as for PathSim;
    the platform's full output function costs about ten times its connected part)."""

    def __init__(self, system, record):
        super().__init__(system)
        self.where = signal_index(self.nodes, record)
        connected = [set() for _ in self.nodes]
        for nd in self.nodes:
            for src, s_sl, _ in nd.links:
                connected[src].update(range(s_sl.start, s_sl.stop))
        recorded = [set(c) for c in connected]
        for i, j in self.where:
            recorded[i].add(j)
        self._rhs_g = [self._restricted(nd, c) for nd, c in zip(self.nodes, connected)]
        self._out_g = [self._restricted(nd, r) for nd, r in zip(self.nodes, recorded)]

    @staticmethod
    def _restricted(nd, indices):
        idx = sorted(indices)
        g = nd.comp.block.output_function(idx) if idx else None
        return g, idx

    def _outputs(self, t, X, functions):
        X = np.asarray(X, dtype=float).tolist()  # Python floats: the generated code's speed
        t = float(t)
        ys, us = [], []
        for k, (nd, (g, idx), a, b) in enumerate(zip(self.nodes, functions, self.offsets,
                                                     self.offsets[1:])):
            u = [0.0] * nd.nu  # inputs from later blocks do not reach the outputs read
            for src, s_sl, d_sl in nd.links:
                if src < k:
                    u[d_sl] = ys[src][s_sl]
            us.append(u)
            y = [0.0] * nd.ny
            if g is not None:
                for i, v in zip(idx, g(t, X[a:b], u, nd.p)):
                    y[i] = v
            ys.append(y)
        for k, nd in enumerate(self.nodes):  # complete inputs for the derivatives
            for src, s_sl, d_sl in nd.links:
                if src >= k:
                    us[k][d_sl] = ys[src][s_sl]
        return ys, us

    def outputs(self, t, X):
        return self._outputs(t, X, self._rhs_g)

    def __call__(self, t, X):
        ys, us = self._outputs(t, X, self._rhs_g)
        X = np.asarray(X, dtype=float).tolist()
        dX = []
        for nd, u, a, b in zip(self.nodes, us, self.offsets, self.offsets[1:]):
            if nd.nx:
                dX.extend(nd.f(t, X[a:b], u, nd.p))
        return dX

    def recorded(self, t, X) -> list:
        """The recorded scalar outputs at (t, X)."""
        ys, _ = self._outputs(t, X, self._out_g)
        return [ys[i][j] for i, j in self.where]


class FusedRHS(LoopRHS):
    """:class:`LoopRHS` whose right-hand side is ONE generated straight-line function: every
    block's generated functions printed inline, the transfers reduced to names, repeated
    expressions computed once (``cosim.fused.fused_rk4(..., rates=True)``: the monolithic
    engine's first RK4 stage, the same operations as the per-block path). The fairest Python
    right-hand side the project can give a peer; the recorded outputs as :class:`LoopRHS`."""

    def __init__(self, system, record):
        super().__init__(system, record)
        from cosim.engines import MonolithicEngine
        from cosim.fused import fused_rk4
        engine = MonolithicEngine(system)
        rates = fused_rk4(engine, engine.everything, engine.plan.connected, rates=True)
        if rates is None:
            raise ValueError(f"{system.name}: no fused right-hand side (an algebraic loop or "
                             f"a block function that cannot be inlined)")
        # the engine's state vector (component order) against this class's (self.nodes)
        spans = {comp.name: sl for comp, sl in engine.state_spans}
        order = [j for nd in self.nodes if nd.nx
                 for j in range(spans[nd.name].start, spans[nd.name].stop)]
        self._rates = rates
        self._order = None if order == list(range(len(order))) else order

    def __call__(self, t, X):
        X = np.asarray(X, dtype=float)
        if self._order is None:
            return self._rates(float(t), X.tolist())
        X_engine = [0.0] * len(X)
        for v, j in zip(X.tolist(), self._order):
            X_engine[j] = v
        dX = self._rates(float(t), X_engine)
        return [dX[j] for j in self._order]


def run_control_fused(system, record, stop, output_interval, rtol=RTOL, atol=ATOL):
    """python-control with ONE ``control.nlsys`` for the whole loop: its update function is
    the loop's right-hand side (:class:`FusedRHS`: one generated straight-line function), its
    output function the recorded outputs; no interconnect, no signal names."""
    import control
    rhs = FusedRHS(system, record)
    counter = Counter(rhs)  # right-hand-side evaluations
    loop = control.nlsys(lambda t, x, u, params: counter(t, x),
                         lambda t, x, u, params: rhs.recorded(t, x), states=len(rhs.x0),
                         inputs=0, outputs=len(rhs.where), name="loop", dt=0)
    T = np.linspace(0.0, stop, int(round(stop / output_interval)) + 1)
    resp = control.input_output_response(loop, T, 0, rhs.x0, solve_ivp_method="RK45",
                                         solve_ivp_kwargs=dict(rtol=rtol, atol=atol))
    data = np.asarray(resp.outputs).reshape(len(rhs.where), -1).T
    return resp.time, data, dict(nfev=counter.calls)


# -- PathSim ------------------------------------------------------------------------------------
def run_pathsim(system, record, stop, output_interval, step):
    """PathSim's block library and fixed-step RK4. Each block outputs only the scalar outputs
    that are connected or recorded (its generated output function restricted to them, as
    ``block.output_function`` gives): the platform's state-only outputs then carry no direct
    feedthrough, so PathSim sees the loop's true (acyclic) signal flow. With every output
    exposed, PathSim sees a block-level algebraic loop (platform -> tracker -> motor ->
    platform) and its accelerated fixed-point loop solver does not converge on it (PathSim
    0.27: 'algebraic loop not converged')."""
    from pathsim import Connection, Simulation
    from pathsim.blocks import DynamicalFunction, DynamicalSystem, Scope
    from pathsim.solvers import RK4
    nodes = nodes_in_order(system)
    counter = count_first_rhs(nodes)
    where = signal_index(nodes, record)
    used = [set() for _ in nodes]
    for nd in nodes:
        for src, s_sl, _ in nd.links:
            used[src].update(range(s_sl.start, s_sl.stop))
    for i, j in where:
        used[i].add(j)
    used = [sorted(u) for u in used]
    pos = [{j: k for k, j in enumerate(u)} for u in used]
    blocks = []
    for nd, idx in zip(nodes, used):
        f, p = nd.f, nd.p
        g = nd.comp.block.output_function(idx)
        if nd.nx:
            blk = DynamicalSystem(
                func_dyn=lambda x, u, t, f=f, p=p, n=nd.nu: np.array(f(t, x, u[:n], p)),
                func_alg=lambda x, u, t, g=g, p=p, n=nd.nu: np.array(g(t, x, u[:n], p)),
                initial_value=nd.x0.copy())
        else:
            blk = DynamicalFunction(func=lambda u, t, g=g, p=p, n=nd.nu: np.array(g(t, [], u[:n], p)))
        blocks.append(blk)
    connections = []
    for k, nd in enumerate(nodes):
        for src, s_sl, d_sl in nd.links:
            ports = [pos[src][j] for j in range(s_sl.start, s_sl.stop)]
            connections.append(Connection(blocks[src][ports], blocks[k][list(range(d_sl.start, d_sl.stop))]))
    scope = Scope(sampling_period=output_interval)
    for j, (i, idx) in enumerate(where):
        connections.append(Connection(blocks[i][pos[i][idx]], scope[j]))
    sim = Simulation(blocks + [scope], connections, dt=step, Solver=RK4, log=False)
    sim.run(stop)
    t, data = scope.read()
    return np.asarray(t), np.asarray(data).T, dict(nfev=counter.calls)
