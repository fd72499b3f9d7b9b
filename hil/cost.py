"""What a step and the interrupts cost in core cycles, from the image's disassembly (``it3gen bench``).

Two things the emulators' counters do not give:

* :func:`trace_m3_steps`: QEMU traces the Cortex-M3 bench image one
  instruction per translation block (``-singlestep -d exec,nochain``); every
  step's instructions are counted exactly from the step function's entry to
  its return address (SysTick ticks are ~42 instructions), and the trace is
  priced by :func:`m3_cycles`.
* :func:`m3_cycles`: a cycle MODEL of an executed Cortex-M3 instruction
  sequence: the Cortex-M3 TRM's instruction timings (worst case of a range)
  plus the STM32F1's flash at 72 MHz (2 wait states, 64-bit fetches behind a
  prefetch buffer). Assumptions, also in docs/firmware.md ("Bench"):
  a sequential run of instructions costs max(its execution cycles, 3 cycles per
  64 bits fetched); a taken branch (anything that writes the PC) costs 1 + 2
  (pipeline refill) + 2 (the target's fetch misses the prefetch buffer); a
  PC-relative load (literal pool, in flash) 2 + 2 wait states; other loads
  are priced as SRAM loads (2 cycles); UMULL/SMULL/UMLAL/SMLAL 5 (the TRM's
  3-5, without early termination); SDIV/UDIV 12 (2-12). A model, not a
  measurement: the output and bench.json say so (``cycles_model_*``).
* :func:`isr_cycles`: each interrupt handler of the board code priced once
  through every instruction of its body (each branch not taken, each loop
  once) plus the core's exception entry and return; AVR cycles from the
  AVR instruction set manual.
"""

from __future__ import annotations

import re
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

from .emulators import EmulatorError, EmulatorTimeout, QEMU_ARM, _kill_group, _new_log, _require, _spawn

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


def writes_pc(insn: Insn) -> bool:
    m, ops = _base(insn.mnemonic), insn.operands
    return (m in ("b", "bl", "blx", "bx", "cbz", "cbnz", "tbb", "tbh") or ops.startswith("pc,")
            or (m in ("pop", "ldm", "ldmia") and "pc" in ops))


def m3_cycles(pcs: list[int], insns: dict[int, Insn]) -> int:
    """Modelled cycles of an executed sequence of instruction addresses (module docstring: the assumptions)."""
    total = exec_run = bytes_run = 0
    for k, pc in enumerate(pcs):
        insn = insns[pc]
        exec_run += m3_exec_cycles(insn)
        bytes_run += insn.size
        taken = k + 1 < len(pcs) and pcs[k + 1] != pc + insn.size
        if taken or k + 1 == len(pcs):
            total += max(exec_run, -(-bytes_run // M3_FETCH_BYTES) * (M3_FLASH_WS + 1))
            exec_run = bytes_run = 0
            if taken:
                total += M3_REFILL + M3_FLASH_WS
    return total


# ---- exact Cortex-M3 instruction counts from a QEMU trace ---------------------------------

_TRACE_PC_RE = re.compile(rb"\[[0-9a-f]+/([0-9a-f]+)/")


def step_call_return(insns: dict[int, Insn], step_symbol: str) -> int:
    """The return address of the bench loop's call to the step function."""
    calls = [a for a, i in insns.items() if _base(i.mnemonic) == "bl" and i.operands.endswith(f"<{step_symbol}>")]
    if len(calls) != 1:
        raise EmulatorError(f"the bench image calls {step_symbol} {len(calls)} times, expected once")
    return calls[0] + insns[calls[0]].size


def trace_m3_steps(elf: Path, step_symbol: str, timeout_s: float = 300.0) -> tuple[list[int], list[int]]:
    """(exact instructions, modelled cycles) of every step of a stm32f1 bench image, from a QEMU trace.

    One instruction per translation block, every execution logged: a step is
    the instructions from ``step_symbol``'s entry to the call's return address
    (the interrupts taken inside it included: none in practice, see
    docs/firmware.md). The trace is read as it is written and QEMU stopped at
    ``hal_halt``.
    """
    insns, funcs = disassemble(elf, "stm32f1")
    entry, ret = funcs[step_symbol][0], step_call_return(insns, step_symbol)
    halt = funcs["hal_halt"][0]
    _require(QEMU_ARM)
    cmd = [QEMU_ARM, "-M", "stm32vldiscovery", "-nographic", "-monitor", "none", "-kernel", str(elf),
           "-serial", "null", "-icount", "shift=0,align=off,sleep=off", "-singlestep",
           "-d", "exec,nochain", "-D", "/dev/stdout"]
    log = _new_log("qemu-trace-", None)
    proc = _spawn(cmd, log, stdout=subprocess.PIPE)
    counts, cycles, pcs, inside = [], [], [], False
    deadline = time.monotonic() + timeout_s
    try:
        for n, line in enumerate(proc.stdout):
            m = _TRACE_PC_RE.search(line)
            if m is None:
                continue
            pc = int(m.group(1), 16)
            if inside:
                if pc == ret:
                    counts.append(len(pcs))
                    cycles.append(m3_cycles(pcs, insns))
                    inside, pcs = False, []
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
    if not counts:
        raise EmulatorError("the QEMU trace has no step")
    return counts, cycles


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

