"""The generated stage cut to the state derivatives and some outputs (the compiled engine's
output points, :meth:`fmu.compiled.CompiledModel.stage_cut`): text processing of the
sk_model.c that :func:`fmu.stage.stage_source` writes, needing no SymPy (a warm process
imports none)."""
from __future__ import annotations

import re


def unused_line(args: str) -> str:
    """C line that uses the arguments ``args`` ('t, P, K'): no unused-parameter warnings."""
    return "    " + " ".join(f"(void){a};" for a in args.split(", "))


#: a part's stage function in the text stage_source writes, and the lines of its body
_PART_STAGE = re.compile(r"^static void part(\d+)_stage\(.*?\)\n\{\n(.*?)^\}$", re.S | re.M)
_LOCAL = re.compile(r"^    const double (\w+) = (.*);$")
_STORE = re.compile(r"^    (Y|U|DX)\[(\d+)\] = (.*);$")
_NAME = re.compile(r"\b[A-Za-z_]\w*\b")
_TF = re.compile(r"\bTF\[(\d+)\]")
#: a part's time functions of its derivatives (stage_source), and the TF elements it stores
_PART_DERIVATIVE_TIMES = re.compile(
    r"^static void part\d+_derivative_time_functions\(.*?\)\n\{\n(.*?)^\}$", re.S | re.M)
_TF_STORE = re.compile(r"^    TF\[(\d+)\] = ", re.M)

#: the name of the function stage_cut_source writes (SkStageFn, fmu/runtime/sk_runtime.h)
STAGE_CUT = "sk_stage_cut_fn"
#: the int it writes beside it: 1 if the function reads time functions that the derivatives
#: do not (then the runtime evaluates all of them for it, sk_stage_cut's all_tf)
STAGE_CUT_ALL_TF = "sk_stage_cut_all_time_functions"


def stage_cut_source(model_c: str, outputs) -> str:
    """C of ``sk_stage_cut_fn(t, X, U, Y, P, K, TF, DX)`` (an SkStageFn): the state
    derivatives and the outputs ``Y[i]``, i in ``outputs``, from the text ``model_c`` of the
    model's sk_model.c: each connected part's stage lines that those stores need, in the
    stage's order, and nothing else (no other output, no connected input). The lines are the
    stage's own (the one elimination, not a new one restricted to the outputs, whose trees
    could round differently), so the values are sk_stage's bit for bit. The text is a
    translation unit of its own: the model's preamble (includes, constants), the function
    and ``int`` :data:`STAGE_CUT_ALL_TF` (0 if every time function it reads is one that the
    model's ``sk_derivative_time_functions`` evaluates), exported."""
    wanted = {int(i) for i in outputs}
    preamble = model_c[:model_c.index("\n/* ---- ")]
    parts = list(_PART_STAGE.finditer(model_c))
    if not parts or len(parts) != len(re.findall(r"^static void part\d+_stage\(", model_c,
                                                 re.M)):
        raise ValueError("sk_model.c: its part<n>_stage functions are not as stage_source "
                         "writes them")
    blocks = []
    for m in parts:
        locals_, stores = {}, []
        for line in m[2].splitlines():
            if (d := _LOCAL.match(line)):
                locals_[d[1]] = line
            elif (st := _STORE.match(line)):
                if st[1] == "DX" or st[1] == "Y" and int(st[2]) in wanted:
                    stores.append((line, st[3]))
            elif not line.startswith("    (void)"):  # anything else: not cut blindly
                raise ValueError(f"sk_model.c: part{m[1]}_stage has a line stage_source does "
                                 f"not write: {line.strip()[:80]!r}")
        needed, todo = set(), [n for _, e in stores for n in _NAME.findall(e)]
        while todo:
            name = todo.pop()
            if name in locals_ and name not in needed:
                needed.add(name)
                todo += _NAME.findall(_LOCAL.match(locals_[name])[2])
        if stores:
            blocks += [f"    {{ /* connected part {m[1]} */",
                       *("    " + line for n, line in locals_.items() if n in needed),
                       *("    " + line for line, _ in stores), "    }"]
    args = "t, X, U, Y, P, K, TF, DX"
    derivative_times = {int(k) for f in _PART_DERIVATIVE_TIMES.finditer(model_c)
                        for k in _TF_STORE.findall(f[1])}
    all_tf = int(not {int(k) for line in blocks for k in _TF.findall(line)} <= derivative_times)
    return "\n".join([
        preamble, "",
        "#if defined(_WIN32)", "#define SK_CUT_API __declspec(dllexport)", "#else",
        '#define SK_CUT_API __attribute__((visibility("default")))', "#endif", "",
        f"/* the state derivatives and the outputs {sorted(wanted)} at (t, X): sk_stage's "
        f"lines they need */",
        f"SK_CUT_API void {STAGE_CUT}(double t, const double *X, const double *U, double *Y, "
        f"const double *P, const double *K, const double *TF, double *DX);",
        f"SK_CUT_API void {STAGE_CUT}(double t, const double *X, const double *U, double *Y, "
        f"const double *P, const double *K, const double *TF, double *DX)",
        "{", *blocks, unused_line(args), "}", "",
        "/* 1: the function reads time functions that sk_derivative_time_functions does not "
        "evaluate */",
        f"SK_CUT_API extern const int {STAGE_CUT_ALL_TF};",
        f"SK_CUT_API const int {STAGE_CUT_ALL_TF} = {all_tf};", ""])


__all__ = ["STAGE_CUT", "STAGE_CUT_ALL_TF", "stage_cut_source", "unused_line"]
