"""The order in which the AVR step computes its nodes (codegen.fixed.avr_asm).

`early_saturation` moves each stored state's saturation up to where its argument is still in
registers; `improve_order` searches the rest.

Any order in which every node follows its arguments gives the same integers: a node's value
depends only on its arguments, and the emitter stores each output only after the last read of
the field it overwrites (codegen.fixed.fixed_c.store_ready, recomputed for the new order). The
order decides how long each value holds registers, and with 8 call-clobbered data registers a
value held across a product costs saved registers (a PUSH and a POP per byte) or a spill. The
spec's order is the one CasADi's graph gives, which for the lever arm keeps the innovation e
and the estimate xh3 in registers across the whole law.

`improve_order` is a first-improvement local search: move one node, or one node with the
argument computed just before it for it alone, to any position its arguments and users allow,
and keep the move if the emitted step gets shorter; repeat until no move helps. It is
deterministic, and it starts from (so it never ends worse than) the order it is given.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Callable, Mapping, Sequence

from kappa.codegen.fixed.fixed_c import last_reads
from kappa.codegen.fixed.program import FixedProgram


def reordered(program: FixedProgram, order: Sequence[int]) -> FixedProgram:
    """The same program with its nodes in `order` (old positions), arguments renumbered."""
    new = {old: k for k, old in enumerate(order)}
    nodes = tuple(replace(program.nodes[old], args=tuple(new[a] for a in program.nodes[old].args)) for old in order)
    outputs = {port: new[node] for port, node in program.outputs.items()}
    return replace(program, nodes=nodes, outputs=outputs)


def _groups(program: FixedProgram, order: list[int], node: int, users: dict[int, list[int]]) -> list[list[int]]:
    """What may move with `node`: itself, and with the argument computed just before it that
    only it reads (a product and the sum it feeds move as one)."""
    groups = [[node]]
    at = order.index(node)
    for a in program.nodes[node].args:
        if program.nodes[a].args and users.get(a) == [node] and at > 0 and order[at - 1] == a:
            groups.append([a, node])
    return groups


def improve_order(program: FixedProgram, cycles: Callable[[FixedProgram], float],
                  max_sweeps: int = 6) -> tuple[int, ...]:
    """An order of program's nodes (old positions) whose step `cycles` ranks no worse than the
    given one. cycles(reordered program) -> a cost, math.inf where the back end cannot emit it.
    Nodes without arguments (inputs, constants, state fields) emit no code where they stand:
    they stay in place, and a moved node may pass them."""
    n = len(program.nodes)
    users: dict[int, list[int]] = {}
    for k, node in enumerate(program.nodes):
        for a in node.args:
            users.setdefault(a, []).append(k)
    order = list(range(n))
    best = cycles(program)
    if math.isinf(best):
        return tuple(order)
    computed = [k for k in range(n) if program.nodes[k].args]
    for _ in range(max_sweeps):
        improved = False
        for node in computed:
            for group in _groups(program, order, node, users):
                rest = [k for k in order if k not in group]
                after = [rest.index(a) for g in group for a in program.nodes[g].args if a not in group]
                before = [rest.index(u) for g in group for u in users.get(g, ()) if u not in group]
                first, last = max(after, default=-1) + 1, min(before, default=len(rest))
                for p in range(first, last + 1):
                    trial = rest[:p] + group + rest[p:]
                    if trial == order:
                        continue
                    c = cycles(reordered(program, trial))
                    if c < best:
                        best, order, improved = c, trial, True
                        break
                else:
                    continue
                break
        if not improved:
            break
    return tuple(order)


def early_saturation(program: FixedProgram, aliases: Mapping[tuple[int, int], tuple[int, int]],
                     after_last_use: bool = False) -> tuple[FixedProgram, tuple[int, ...]]:
    """The same program with each saturation of a stored state moved up to just after its
    argument and the last read of the state field it overwrites, where the argument is still
    in registers (the lever arm's x3 = sat(xh3) otherwise reads xh3 back from memory at the
    end); after_last_use: after the argument's last other use instead, where the saturation
    may overwrite it rather than copy it. Same integers: a node's value depends only on its
    arguments. Also returns, for each new position, the node's position in `program` (its
    name t<k> in the C)."""
    last = last_reads(program)
    users: dict[int, int] = {}
    for n in program.nodes:
        for a in n.args:
            users[a] = users.get(a, 0) + 1
    order = list(range(len(program.nodes)))
    for port, node in program.outputs.items():
        n = program.nodes[node]
        if n.kind != "sat" or port not in aliases or users.get(node, 0):
            continue
        arg = n.args[0]
        if after_last_use:
            arg = max([k for k, m in enumerate(program.nodes) if arg in m.args and k != node], default=arg)
        after = max(arg, last.get(aliases[port], -1))
        order.remove(node)
        order.insert(order.index(after) + 1, node)
    return reordered(program, order), tuple(order)
