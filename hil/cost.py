"""What a step and the interrupts cost in core cycles, from the image's disassembly (``it3gen bench``).

What the emulators' counters do not give:

* :func:`trace_m3_steps`: QEMU traces the Cortex-M3 bench image one
  instruction per translation block (``-singlestep -d exec,nochain``); every
  step's instructions are counted exactly from the step function's entry to
  its return address (SysTick ticks are ~42 instructions), and the trace is
  priced by :func:`m3_cycles`.
* :func:`m3_cycles`: a cycle MODEL of an executed Cortex-M3 instruction
  sequence: the Cortex-M3 TRM's instruction timings (worst case of a range)
  plus the STM32F1's flash at 72 MHz (2 wait states, 64-bit fetches behind a
  prefetch buffer). Assumptions, also in docs/firmware.md ("Step cost of the
  examples"): a taken branch (anything that writes the PC) costs 1 + 2
  (pipeline refill) + 2 (the target's fetch misses the prefetch buffer), and
  the sequential run it starts max(its execution cycles, 1 + 3 cycles per
  further 64-bit line fetched); a PC-relative load (literal pool, in flash)
  2 + 2 wait states; other loads
  are priced as SRAM loads (2 cycles); UMULL/SMULL/UMLAL/SMLAL 5 (the TRM's
  3-5, without early termination); SDIV/UDIV 12 (2-12). A model, not a
  measurement: the output and bench.json say so (``cycles_model_*``).
* :func:`trace_stages` (``bench --stages``, both targets): the same trace
  (``qemu-system-avr -M uno`` for the ATmega328P, priced with the AVR
  instruction set manual's cycles, :func:`avr_costs`), every instruction given
  to a stage of the step: by the ``/* stage: KEY */`` region of its source
  line (addr2line), else by the function of the generated C it lies in.
* :func:`isr_cycles`: each interrupt handler of the board code priced once
  through every instruction of its body (each branch not taken, each loop
  once) plus the core's exception entry and return; AVR cycles from the
  AVR instruction set manual.
"""

from __future__ import annotations

import bisect
import re
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from .emulators import EmulatorError, EmulatorTimeout, QEMU_ARM, QEMU_AVR, _kill_group, _new_log, _require, _spawn

# ---- disassembly ------------------------------------------------------------------

_INSN_RE = re.compile(r"^\s*([0-9a-f]+):\t([0-9a-f ]+?)\s*\t(\S+)\s*(.*)$")
_SYM_RE = re.compile(r"^([0-9a-f]+) <([^>]+)>:$")
OBJDUMP = {"stm32f1": "arm-none-eabi-objdump", "atmega328p": "avr-objdump"}


@dataclass(frozen=True)
class Insn:
    size: int            # bytes
    mnemonic: str        # condition and width suffix included (ldr.w, movne, bne.n)
    operands: str


def disassemble(elf: Path, target: str) -> tuple[dict[int, Insn], dict[str, tuple[int, int]]]:
    """The image's instructions by address, and every function's [start, end) by name."""
    proc = subprocess.run([OBJDUMP[target], "-d", str(elf)], capture_output=True, text=True, check=True)
    insns: dict[int, Insn] = {}
    starts: list[tuple[int, str]] = []
    for line in proc.stdout.splitlines():
        if m := _SYM_RE.match(line):
            starts.append((int(m.group(1), 16), m.group(2)))
        elif (m := _INSN_RE.match(line)) and not m.group(3).startswith("."):
            raw = m.group(2).split()
            size = sum(len(r) // 2 for r in raw)
            insns[int(m.group(1), 16)] = Insn(size, m.group(3), m.group(4))
    funcs = {}
    for (start, name), nxt in zip(starts, starts[1:] + [(max(insns, default=0) + 4, "")]):
        funcs[name] = (start, nxt[0])
    return insns, funcs


def function_insns(insns: dict[int, Insn], funcs: dict, name: str) -> list[tuple[int, Insn]]:
    start, end = funcs[name]
    return [(a, insns[a]) for a in sorted(insns) if start <= a < end]


# ---- the Cortex-M3 model ---------------------------------------------------------------

M3_FLASH_WS = 2              # STM32F1 at 72 MHz (RM0008: 2 wait states above 48 MHz)
M3_FETCH_BYTES = 8           # the flash interface's 64-bit line
M3_REFILL = 2                # pipeline refill after a taken branch (TRM: 1-3)
M3_EXC_ENTRY = 12            # TRM: interrupt latency
M3_EXC_EXIT = 12             # TRM: return (unstacking) ~10-12
_COND = ("eq", "ne", "cs", "cc", "hs", "lo", "mi", "pl", "vs", "vc", "hi", "ls", "ge", "lt", "gt", "le", "al")


def _base(mnemonic: str) -> str:
    """ldr.w -> ldr, movne -> mov, bne.n -> b (condition and width dropped; IT blocks keep theirs)."""
    m = mnemonic.split(".")[0]
    if m.startswith("it"):
        return "it"
    for c in _COND:
        if m.endswith(c) and len(m) > len(c) and m[:-len(c)] in _M3_KNOWN:
            return m[:-len(c)]
    return m


_M3_KNOWN = {"b", "bl", "blx", "bx", "cbz", "cbnz", "ldr", "ldrb", "ldrh", "ldrsb", "ldrsh", "ldrd", "str", "strb",
             "strh", "strd", "ldm", "ldmia", "ldmdb", "ldmfd", "stm", "stmia", "stmdb", "stmea", "push", "pop", "mul",
             "mla", "mls", "umull", "smull", "umlal", "smlal", "sdiv", "udiv", "mov", "add", "sub", "tbb", "tbh"}


def _reg_count(operands: str) -> int:
    body = operands[operands.find("{") + 1:operands.find("}")]
    n = 0
    for part in body.split(","):
        part = part.strip()
        if "-" in part:
            lo, hi = (int(re.sub(r"\D", "", p) or 0) for p in part.split("-"))
            n += hi - lo + 1
        elif part:
            n += 1
    return n


def m3_exec_cycles(insn: Insn) -> int:
    """Execution cycles of one instruction (TRM table 18-1, worst case of a range), without fetch or branch cost."""
    m, ops = _base(insn.mnemonic), insn.operands
    if m in ("ldr", "ldrb", "ldrh", "ldrsb", "ldrsh", "str", "strb", "strh", "tbb", "tbh"):
        return 2 + (M3_FLASH_WS if "[pc" in ops else 0)
    if m in ("ldrd", "strd"):
        return 3
    if m in ("ldm", "ldmia", "ldmdb", "ldmfd", "stm", "stmia", "stmdb", "stmea", "push", "pop"):
        return 1 + _reg_count(ops)
    if m in ("mla", "mls"):
        return 2
    if m in ("umull", "smull", "umlal", "smlal"):
        return 5
    if m in ("sdiv", "udiv"):
        return 12
    return 1


def m3_costs(pcs: list[int], insns: dict[int, Insn]) -> list[int]:
    """Modelled cycles of each instruction of an executed sequence of addresses (module docstring: the
    assumptions); a fetch-bound run's extra cycles and a taken branch's penalty go to the run's last one."""
    costs, exec_run, bytes_run = [], 0, 0
    for k, pc in enumerate(pcs):
        insn = insns[pc]
        costs.append(m3_exec_cycles(insn))
        exec_run += costs[-1]
        bytes_run += insn.size
        taken = k + 1 < len(pcs) and pcs[k + 1] != pc + insn.size
        if taken or k + 1 == len(pcs):
            lines = -(-bytes_run // M3_FETCH_BYTES)          # the first one: in the branch penalty
            costs[-1] += max(0, 1 + (lines - 1) * (M3_FLASH_WS + 1) - exec_run)
            exec_run = bytes_run = 0
            if taken:
                costs[-1] += M3_REFILL + M3_FLASH_WS
    return costs


def m3_cycles(pcs: list[int], insns: dict[int, Insn]) -> int:
    """Modelled cycles of an executed sequence of instruction addresses."""
    return sum(m3_costs(pcs, insns))


_AVR_SKIPS = ("cpse", "sbrc", "sbrs", "sbic", "sbis")


def avr_costs(pcs: list[int], insns: dict[int, Insn]) -> list[int]:
    """Cycles of each executed AVR instruction (:func:`avr_cycles`; a taken conditional branch +1, a skip
    +1 per word skipped). AVR timing is fixed per instruction: this is the datasheet's count, not a model."""
    costs = []
    for k, pc in enumerate(pcs):
        insn = insns[pc]
        c = avr_cycles(insn.mnemonic)
        nxt = pcs[k + 1] if k + 1 < len(pcs) else pc + insn.size
        if nxt != pc + insn.size:
            if insn.mnemonic.startswith("br"):
                c += 1
            elif insn.mnemonic in _AVR_SKIPS:
                c += (nxt - pc - insn.size) // 2
        costs.append(c)
    return costs


# ---- QEMU traces: every executed instruction of every step ---------------------------------

_TRACE_PC_RE = re.compile(rb"\[[0-9a-f]+/([0-9a-f]+)/")
_CALLS = ("bl", "call", "rcall")


def step_call_return(insns: dict[int, Insn], step_symbol: str) -> int:
    """The return address of the bench loop's call to the step function."""
    calls = [a for a, i in insns.items() if _base(i.mnemonic) in _CALLS and i.operands.endswith(f"<{step_symbol}>")]
    if len(calls) != 1:
        raise EmulatorError(f"the bench image calls {step_symbol} {len(calls)} times, expected once")
    return calls[0] + insns[calls[0]].size


def _qemu_trace_command(elf: Path, target: str) -> list[str]:
    if target == "stm32f1":
        return [QEMU_ARM, "-M", "stm32vldiscovery", "-nographic", "-monitor", "none", "-kernel", str(elf),
                "-serial", "null", "-icount", "shift=0,align=off,sleep=off", "-singlestep",
                "-d", "exec,nochain", "-D", "/dev/stdout"]
    return [QEMU_AVR, "-M", "uno", "-nographic", "-monitor", "none", "-bios", str(elf), "-serial", "null",
            "-singlestep", "-d", "exec,nochain", "-D", "/dev/stdout"]


def iter_steps(elf: Path, target: str, step_symbol: str, max_steps: int | None = None,
               timeout_s: float = 300.0) -> Iterator[list[int]]:
    """The executed addresses of every step (the first ``max_steps``) of a bench image, from a QEMU trace,
    one step at a time (a long trace is never held whole).

    One instruction per translation block, every execution logged: a step is
    the instructions from ``step_symbol``'s entry to the call's return address.
    The trace is read as it is written and QEMU stopped at ``hal_halt`` (or
    after ``max_steps``).
    """
    insns, funcs = disassemble(elf, target)
    entry, ret = funcs[step_symbol][0], step_call_return(insns, step_symbol)
    halt = funcs["hal_halt"][0]
    cmd = _qemu_trace_command(elf, target)
    _require(cmd[0])
    log = _new_log("qemu-trace-", None)
    proc = _spawn(cmd, log, stdout=subprocess.PIPE)
    pcs, inside, steps = [], False, 0
    deadline = time.monotonic() + timeout_s
    try:
        for n, line in enumerate(proc.stdout):
            m = _TRACE_PC_RE.search(line)
            if m is None:
                continue
            pc = int(m.group(1), 16)
            if inside:
                if pc == ret:
                    yield pcs
                    inside, pcs, steps = False, [], steps + 1
                    if max_steps is not None and steps == max_steps:
                        break
                else:
                    pcs.append(pc)
            elif pc == entry:
                inside, pcs = True, [pc]
            elif pc == halt:
                break
            if n % 100_000 == 0 and time.monotonic() > deadline:
                raise EmulatorTimeout(f"the QEMU trace did not reach hal_halt within {timeout_s:.0f} s")
        else:
            raise EmulatorError(f"QEMU exited (status {proc.poll()}) before the bench image halted: "
                                f"{log.read_text(errors='replace')[-300:]}")
    finally:
        _kill_group(proc)
    log.unlink(missing_ok=True)
    if not steps:
        raise EmulatorError("the QEMU trace has no step")


def trace_steps(elf: Path, target: str, step_symbol: str, max_steps: int | None = None,
                timeout_s: float = 300.0) -> list[list[int]]:
    """The executed addresses of every step (:func:`iter_steps`), all of them."""
    return list(iter_steps(elf, target, step_symbol, max_steps, timeout_s))


def trace_m3_steps(elf: Path, step_symbol: str, timeout_s: float = 300.0) -> tuple[list[int], list[int]]:
    """(exact instructions, modelled cycles) of every step of a stm32f1 bench image (:func:`iter_steps`;
    an interrupt taken inside a step is counted in it: none in practice, see docs/firmware.md)."""
    insns, _ = disassemble(elf, "stm32f1")
    counts, cycles = [], []
    for pcs in iter_steps(elf, "stm32f1", step_symbol, timeout_s=timeout_s):
        counts.append(len(pcs))
        cycles.append(m3_cycles(pcs, insns))
    return counts, cycles


# ---- stages -----------------------------------------------------------------------------------

# The stages of a step, in the order the generated C runs them: the keys of its ``/* stage: KEY */`` comments.
STAGES = {"errors": "errors and estimates", "memberships": "memberships", "cuts": "cuts", "firing": "firing",
          "reciprocals": "D(s) and reciprocals", "type_reduction": "type reduction",
          "theta_zeta_36": "θ·ζ and (36)", "compensator": "compensator", "control_law": "control law",
          "bounds_38": "(38)", "observer": "observer"}
UNMARKED = "step (unmarked)"
# Without markers: the stage of an FLS function kept out of line, by the end of its name.
FUNCTION_STAGES = {"mf": "memberships", "levels": "cuts, firing, D(s) and reciprocals", "zeta": "type reduction",
                   "out": "θ·ζ and (36)"}
ADDR2LINE = {"stm32f1": "arm-none-eabi-addr2line", "atmega328p": "avr-addr2line"}
_MARKER_RE = re.compile(r"/\*\s*stage:\s*(\w+)\s*\*/")


def marked_lines(source: Path) -> dict[int, str]:
    """Line number -> stage key of every line of a generated C file in a marked region: from a
    ``/* stage: KEY */`` comment to the next one or to the end of its function (a ``}`` in column 0)."""
    lines, key = {}, None
    for n, text in enumerate(source.read_text().splitlines(), 1):
        if m := _MARKER_RE.search(text):
            key = m.group(1)
        elif text.startswith("}"):
            key = None
        if key is not None:
            lines[n] = key
    return lines


def source_frames(elf: Path, target: str, pcs: list[int]) -> dict[int, list[tuple[str, str, int]]]:
    """Per address its (function, file, line) frames, innermost first (the inlined calls' chain), from one
    ``addr2line -a -f -i`` call; line 0 where there is no line info."""
    proc = subprocess.run([ADDR2LINE[target], "-e", str(elf), "-a", "-f", "-i"], capture_output=True, text=True,
                          input="".join(f"0x{pc:x}\n" for pc in pcs), check=True)
    frames: dict[int, list] = {}
    lines = proc.stdout.splitlines()
    k = 0
    while k < len(lines):
        if lines[k].startswith("0x"):
            current = frames.setdefault(int(lines[k], 16), [])
            k += 1
            continue
        file, _, rest = (lines[k + 1] if k + 1 < len(lines) else "??:0").rpartition(":")
        number = rest.split(" ")[0]
        current.append((lines[k], file, int(number) if number.isdigit() else 0))
        k += 2
    return frames


def fls_label(function: str, prefix: str) -> str | None:
    """ctl_fls_c1_b_levels.isra.0 -> 'b[x] of channel 1'; None for a function of no FLS."""
    m = re.match(rf"{re.escape(prefix)}_fls_c(\d+)_([a-z]+)(?:_|$|\.)", function)
    return f"{m.group(2)}[x] of channel {m.group(1)}" if m else None


def _function_stage(function: str, prefix: str) -> tuple[str, str | None] | None:
    """The stage of a function of the generated C kept out of line, by its name (no markers in the C)."""
    base = function.split(".")[0]
    if base == f"{prefix}_step":
        return UNMARKED, None
    label = fls_label(base, prefix)
    stage = FUNCTION_STAGES.get(base.rsplit("_", 1)[-1])
    return (stage, label) if label and stage else None


def trace_stages(elf: Path, target: str, prefix: str, max_steps: int, source: Path | None = None) -> dict:
    """Where the first ``max_steps`` steps of a bench image go, by stage (:data:`STAGES`) and by FLS: per stage
    the mean instructions and cycles (the Cortex-M3 model; the AVR datasheet's cycles) over the steps, and the
    stage's share.

    With ``/* stage: KEY */`` markers in the generated C ``source`` (:func:`marked_lines`), every traced
    address goes to the stage of its source line (addr2line: the outermost inlined frame in a marked line),
    its FLS from the frames' function names; without them, by function: the step and the FLS functions kept
    out of line (:data:`FUNCTION_STAGES`). An address of neither (an out-of-line helper, libgcc) belongs to
    the stage that ran before it (its caller); the interrupt handlers' instructions (QEMU's AVR timer follows
    host time) are left out.
    """
    insns, funcs = disassemble(elf, target)
    isr = set(ISRS[target].values()) | {"__vectors", "__bad_interrupt"}
    starts = sorted((start, name) for name, (start, _) in funcs.items())
    keys = [start for start, _ in starts]

    def function_of(pc: int) -> str:
        k = bisect.bisect_right(keys, pc) - 1
        return starts[k][1] if k >= 0 else ""

    steps = trace_steps(elf, target, f"{prefix}_step", max_steps=max_steps)
    owner = {pc: function_of(pc) for pcs in steps for pc in pcs}
    steps = [[pc for pc in pcs if owner[pc] not in isr] for pcs in steps]
    marks = marked_lines(source) if source is not None else {}
    if marks:
        stage_of = {}
        for pc, frames in source_frames(elf, target, sorted({pc for pcs in steps for pc in pcs})).items():
            marked = [marks[line] for _, file, line in frames if Path(file).name == source.name and line in marks]
            label = next((fls for f, _, _ in frames if (fls := fls_label(f, prefix))), None)
            stage_of[pc] = (STAGES.get(marked[-1], marked[-1]), label) if marked else None
    else:
        stage_of = {pc: _function_stage(f, prefix) for pc, f in owner.items()}
    price = m3_costs if target == "stm32f1" else avr_costs
    totals: dict[tuple[str, str | None], list[int]] = {}
    for pcs in steps:
        current = (UNMARKED, None)
        for pc, cycles in zip(pcs, price(pcs, insns)):
            current = stage_of.get(pc) or current
            t = totals.setdefault(current, [0, 0])
            t[0] += 1
            t[1] += cycles
    all_cycles, n = sum(c for _, c in totals.values()), len(steps)
    by_stage: dict[str, list[int]] = {}
    for (stage, _), (i, c) in totals.items():           # in the order the stages first ran
        t = by_stage.setdefault(stage, [0, 0])
        t[0] += i
        t[1] += c

    def row(i: int, c: int, **names) -> dict:
        return {**names, "instructions": round(i / n), "cycles": round(c / n), "share": c / all_cycles}

    return {"steps": n, "cycles_are": "model" if target == "stm32f1" else "AVR datasheet cycles",
            "attributed_by": "source lines (stage markers)" if marks else "functions (no stage markers in the C)",
            "stages": [row(i, c, stage=stage) for stage, (i, c) in by_stage.items()],
            "by_fls": [row(i, c, stage=stage, fls=fls) for (stage, fls), (i, c) in totals.items() if fls]}


# ---- interrupts -----------------------------------------------------------------------------

AVR_EXC_ENTRY = 4 + 3        # push PC and jump to the vector (4), the vector's jmp (3)


def avr_cycles(mnemonic: str) -> int:
    """AVR instruction cycles (ATmega328P, AVR instruction set manual), branches not taken."""
    m = mnemonic
    if m in ("ret", "reti", "call", "icall"):
        return 4
    if m in ("jmp", "rcall", "lpm", "elpm"):
        return 3
    if m in ("push", "pop", "lds", "sts", "ld", "ldd", "st", "std", "rjmp", "ijmp", "adiw", "sbiw", "mul", "muls",
             "mulsu", "fmul", "fmuls", "fmulsu", "cbi", "sbi"):
        return 2
    return 1


# The interrupts the board code enables (firmware/boards/*/hal_*.c): the UART's receive interrupt (one per
# byte received) and the timer that extends the cycle counter (one per wrap of its counter, in CPU cycles).
ISRS = {"stm32f1": {"uart_rx": "USART1_IRQHandler", "counter_wrap": "SysTick_Handler"},
        "atmega328p": {"uart_rx": "__vector_18", "counter_wrap": "__vector_13"}}
COUNTER_WRAP_CYCLES = {"stm32f1": 1 << 24, "atmega328p": 1 << 16}


def isr_cycles(elf: Path, target: str) -> dict[str, int]:
    """Cycles of one run of each interrupt handler of :data:`ISRS` in the image: every instruction of the body
    once, plus the exception entry and return (module docstring)."""
    insns, funcs = disassemble(elf, target)
    out = {}
    for role, name in ISRS[target].items():
        if name not in funcs:
            raise EmulatorError(f"the image has no interrupt handler {name}")
        body = function_insns(insns, funcs, name)
        if target == "stm32f1":
            out[role] = M3_EXC_ENTRY + M3_EXC_EXIT + sum(m3_exec_cycles(i) for _, i in body)
        else:
            out[role] = AVR_EXC_ENTRY + sum(avr_cycles(i.mnemonic) for _, i in body)
    return out


def interrupt_load(isr: dict[str, int], target: str, period_cycles: float, meas_bytes: int) -> dict:
    """What the interrupts cost in one control period of the realtime firmware, at most: one MEAS frame
    received (``meas_bytes`` on the wire, one receive interrupt each) and every wrap of the cycle counter
    that can fall in a period."""
    wraps = -(-int(period_cycles) // COUNTER_WRAP_CYCLES[target])
    return {"uart_rx_cycles": isr["uart_rx"], "uart_rx_per_period": meas_bytes,
            "counter_wrap_cycles": isr["counter_wrap"], "counter_wrap_per_period": wraps,
            "cycles_per_period": isr["uart_rx"] * meas_bytes + isr["counter_wrap"] * wraps}

