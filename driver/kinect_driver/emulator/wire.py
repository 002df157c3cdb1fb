"""The isochronous wire: microframe scheduling, pacing, faults, and filling the driver's transfers.

Model (docs/usb-seam.md §3): each endpoint has a microframe cursor and a FIFO of submitted
transfers; a transfer of n packets takes the next n microframes (ISO ASAP). A stream run lays frame
k's first packet in microframe ``start + round(k * 800 / 3)`` (30 fps at 8000 microframes/s), then
one packet per microframe; microframes in between carry zero-length packets.

* ``realtime``: microframes pass on the monotonic clock whether or not a transfer is queued; a
  transfer submitted at microframe t takes microframes from t + 1 on, and packets of microframes no
  transfer covers are lost (counted, and their frames marked faulted).
* ``unpaced``: microframes pass only as transfers are filled, so nothing is lost; while a stream is
  off its endpoint's transfers stay pending.

One thread (this module's) does all generation, rendering and copying; ``handle_events`` only runs
callbacks. Frames are rendered lazily: a frame whose packets are all lost is never rendered.
"""

from __future__ import annotations

import heapq
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .constants import (
    EP_DEPTH,
    EP_VIDEO,
    ISO_MAX_PACKET,
    LIBUSB_ERROR_BUSY,
    LIBUSB_ERROR_NO_DEVICE,
    LIBUSB_ERROR_NOT_FOUND,
    MICROFRAMES_PER_S,
    TRANSFER_CANCELLED,
    TRANSFER_COMPLETED,
    TRANSFER_NO_DEVICE,
    TRANSFER_OVERFLOW,
)
from .faults import Faults, FramePlan, draw_plan, identity_plan, link_reorder
from .history import FrameRecord, History
from .isolib import FILLING, IDLE, QUEUED, EventContext, Transfer
from .packetizer import MODES, Packetizer, StreamMode, timestamp

COMPLETING = 3
MIN_PASS_S = 0.002
LOSS_GRACE_MF = 16
Renderer = Callable[[str, str, int, object], np.ndarray]
_STREAM_CODE = {"depth": 1, "ir": 2}


@dataclass
class _Stats:
    frames_sent: int = 0
    packets_sent: int = 0
    packets_lost_no_transfer: int = 0
    packets_faulted: int = 0


class _Frame:
    """One frame of a run on its way to the wire."""

    __slots__ = ("data", "k", "plan", "pos", "published", "record", "start", "w")

    def __init__(self, k: int, start: int, plan: FramePlan, record: FrameRecord) -> None:
        self.k, self.start, self.plan, self.record = k, start, plan, record
        self.w = len(plan.rows)
        self.pos = 0
        self.published = False
        self.data: np.ndarray | None = None


class _Run:
    """One stream run: from a stream-on register write to the stream-off write (or unplug)."""

    def __init__(self, wire: Wire, ep: _Endpoint, mode: StreamMode, start_mf: int, run_index: int) -> None:
        self.wire, self.ep, self.mode = wire, ep, mode
        self.packetizer = wire.packetizer(mode.name)
        self.start_mf = start_mf
        self.run_index = run_index
        self.seq0 = ep.seq
        self.epoch = wire.epoch
        self.next_k = 0
        self.frames: deque[_Frame] = deque()
        self.plans: dict[int, FramePlan] = {}
        self.delay = 0
        self.last_end = start_mf
        self.bases: OrderedDict[int, np.ndarray] = OrderedDict()
        self.sensors: dict[int, object] = {}

    def sensor(self, k: int) -> object:
        """The sensor state (motor tilt, robot pose) frame k is rendered from: sampled once, when the
        frame (or a neighbour that borrows its packets) first needs it."""
        state = self.sensors.get(k)
        if state is None:
            state = self.sensors[k] = self.wire.sensor()
            for old in [j for j in self.sensors if j < k - 8]:
                del self.sensors[old]
        return state

    def plan(self, k: int) -> FramePlan:
        plan = self.plans.get(k)
        if plan is None:
            faults = self.wire.faults
            lengths = self.packetizer.lengths
            if faults.active:
                key = (_STREAM_CODE[self.mode.stream], self.epoch, self.run_index, k)
                plan = draw_plan(faults, key, lengths, k)
            else:
                plan = identity_plan(lengths)
            self.plans[k] = plan
        return plan

    def front(self) -> _Frame:
        if self.frames:
            return self.frames[0]
        k = self.next_k
        self.next_k += 1
        plan = self.plan(k)
        del self.plans[k]
        if plan.swap_out_last:
            link_reorder(plan, self.plan(k + 1))
        if plan.stall_before:
            self.delay += round(self.wire.faults.stall_ms * MICROFRAMES_PER_S / 1000)
        nominal = self.start_mf + (k * 800 + 1) // 3 + self.delay
        start = max(nominal, self.last_end)
        record = FrameRecord(self.mode.stream, self.mode.name, k, timestamp(self.mode.stream, k),
                             self.epoch, plan.touched, self.sensor(k))
        frame = _Frame(k, start, plan, record)
        self.last_end = start + frame.w
        self.frames.append(frame)
        return frame

    def base(self, k: int) -> np.ndarray:
        rows = self.bases.get(k)
        if rows is None:
            raw = self.wire.render(self.mode.stream, self.mode.name, k, self.sensor(k))
            m = self.mode.packets
            rows = self.packetizer.build(raw, self.seq0 + k * m, timestamp(self.mode.stream, k))
            self.bases[k] = rows
            while len(self.bases) > 4:
                self.bases.popitem(last=False)
        return rows

    def data(self, frame: _Frame) -> np.ndarray:
        if frame.data is None:
            plan = frame.plan
            if plan.identity:
                frame.data = self.base(frame.k)
            else:
                if plan.src is None:
                    data = self.base(frame.k)[plan.rows]
                else:
                    data = np.empty((frame.w, ISO_MAX_PACKET), dtype=np.uint8)
                    for offset in np.unique(plan.src):
                        sel = plan.src == offset
                        data[sel] = self.base(frame.k + int(offset))[plan.rows[sel]]
                for wi, (positions, deltas) in plan.corrupt.items():
                    data[wi, positions] = (data[wi, positions].astype(np.int64) + deltas) & 0xFF
                frame.data = data
        return frame.data

    def end(self) -> None:
        """Stop: a frame already started but not complete is marked faulted; seq moves on."""
        for frame in self.frames:
            if frame.published and frame.pos < frame.w:
                frame.record.faulted = True
        self.ep.seq = (self.seq0 + self.next_k * self.mode.packets) & 0xFF


@dataclass
class _Endpoint:
    address: int
    stream: str
    queue: deque[Transfer] = field(default_factory=deque)
    events: deque[tuple[str, str | None, int | None]] = field(default_factory=deque)
    cursor: int = 0
    run: _Run | None = None
    seq: int = 0
    runs: int = 0
    filling: Transfer | None = None
    # How late (microframes) the wire thread delivered completions in its last pass that
    # completed any (the largest). Bounds the credit a resubmission can still claim (below).
    lag: int = 0
    stats: _Stats = field(default_factory=_Stats)


class Wire:
    """Owns the endpoints of the emulated camera, the pacing thread, and the plug state of the wire."""

    def __init__(self, *, pace: str, faults: Faults, render: Renderer, history: History,
                 ctx: EventContext, sensor: Callable[[], object] | None = None,
                 name: str = "kinect-emulator-wire") -> None:
        if pace not in ("realtime", "unpaced"):
            raise ValueError(f"pace must be 'realtime' or 'unpaced', got {pace!r}")
        self.pace = pace
        self.faults = faults
        self.render = render
        self.sensor: Callable[[], object] = sensor or (lambda: None)
        self.history = history
        self.ctx = ctx
        self.epoch = 0
        self.plugged = True
        self._packetizers = {name: Packetizer(mode) for name, mode in MODES.items()}
        self._eps = {EP_DEPTH: _Endpoint(EP_DEPTH, "depth"), EP_VIDEO: _Endpoint(EP_VIDEO, "ir")}
        self._cond = threading.Condition(threading.Lock())
        self._timers: list[tuple[float, int, Callable[[], None]]] = []
        self._timer_seq = 0
        self._closed = False
        self._t0 = time.monotonic()
        self._cpu_done = 0.0
        self._thread = threading.Thread(target=self._main, name=name, daemon=True)
        self._thread.start()

    @property
    def thread(self) -> threading.Thread:
        """The wire thread."""
        return self._thread

    # -- called from other threads -------------------------------------------------------------

    def packetizer(self, mode: str) -> Packetizer:
        return self._packetizers[mode]

    def now_mf(self) -> int:
        """The current microframe of the realtime clock."""
        return int((time.monotonic() - self._t0) * MICROFRAMES_PER_S)

    def enqueue(self, t: Transfer) -> int:
        """Queue a validated transfer on its endpoint (libusb_submit_transfer's last step)."""
        ep = self._eps[t.endpoint]
        with self._cond:
            if self._closed or not self.plugged or not t.handle.device.alive:
                return LIBUSB_ERROR_NO_DEVICE
            if t.state != IDLE:
                return LIBUSB_ERROR_BUSY
            t.state = QUEUED
            t.cancel_status = None
            t.frames = []
            # A transfer resubmitted after its completion is credited with how late the wire
            # thread delivered that completion: only the consumer's own lateness loses packets,
            # not the emulator's (its thread competes for the GIL and may wake late).
            t.earliest_mf = self.now_mf() + 1 - t.credit if self.pace == "realtime" else 0
            t.credit = 0
            ep.queue.append(t)
            self._cond.notify_all()
        return 0

    def cancel(self, t: Transfer) -> int:
        ep = self._eps.get(t.endpoint)
        with self._cond:
            if ep is None or t.state not in (QUEUED, FILLING):
                return LIBUSB_ERROR_NOT_FOUND
            t.credit = 0
            if t.state == QUEUED:
                ep.queue.remove(t)
                t.state = COMPLETING
                self.ctx.complete([(t, TRANSFER_CANCELLED)])
            elif t.cancel_status is None:
                t.cancel_status = TRANSFER_CANCELLED
        return 0

    def cancel_handle(self, handle: object, status: int = TRANSFER_CANCELLED,
                      endpoints: tuple[int, ...] = ()) -> None:
        """Finish the queued transfers of one handle (closed, or its alt setting changed) with ``status``.

        A transfer the wire thread is filling at that moment finishes with ``status`` too.
        """
        done = []
        with self._cond:
            for ep in self._eps.values():
                if endpoints and ep.address not in endpoints:
                    continue
                for t in [t for t in ep.queue if t.handle is handle]:
                    ep.queue.remove(t)
                    t.state = COMPLETING
                    done.append((t, status))
                if ep.filling is not None and ep.filling.handle is handle and ep.filling.cancel_status is None:
                    ep.filling.cancel_status = status
            if done:
                self.ctx.complete(done)

    def start_stream(self, endpoint: int, mode: str) -> None:
        """A stream-on register write: the run starts at the current microframe."""
        self._post(endpoint, "start", mode)

    def stop_stream(self, endpoint: int) -> None:
        """A stream-off register write."""
        self._post(endpoint, "stop", None)

    def _post(self, endpoint: int, kind: str, mode: str | None) -> None:
        with self._cond:
            mf = self.now_mf() if self.pace == "realtime" else None
            self._eps[endpoint].events.append((kind, mode, mf))
            self._cond.notify_all()

    def unplug(self) -> None:
        """The device is gone: every submitted transfer completes with NO_DEVICE; runs end."""
        done = []
        with self._cond:
            self.plugged = False
            for ep in self._eps.values():
                for t in ep.queue:
                    t.state = COMPLETING
                    done.append((t, TRANSFER_NO_DEVICE))
                ep.queue.clear()
                ep.events.append(("reset", None, None))
                # A frame begun but not finished can never arrive whole: fault it now, not when the
                # wire thread gets round to the reset (history() may be read before that).
                run = ep.run
                if run is not None:
                    for frame in list(run.frames):  # one C-level copy under the GIL
                        if frame.published and frame.pos < frame.w:
                            frame.record.faulted = True
            # Completions are queued under the wire's lock, so their order is the wire's order: a
            # transfer that completed before the unplug is delivered before these.
            if done:
                self.ctx.complete(done)
            self._cond.notify_all()
        # A transfer the wire thread is filling right now completes as NO_DEVICE when it finishes.

    def replug(self, epoch: int) -> None:
        with self._cond:
            self.epoch = epoch
            self.plugged = True
            for ep in self._eps.values():
                ep.events.append(("reset", None, None))
            self._cond.notify_all()

    def schedule(self, delay_s: float, fn: Callable[[], None]) -> None:
        """Run ``fn`` on the wire thread after ``delay_s`` seconds."""
        with self._cond:
            self._timer_seq += 1
            heapq.heappush(self._timers, (time.monotonic() + delay_s, self._timer_seq, fn))
            self._cond.notify_all()

    def stats(self, stream: str) -> dict[str, int]:
        ep = self._eps[EP_DEPTH if stream == "depth" else EP_VIDEO]
        s = ep.stats
        return {"frames_sent": s.frames_sent, "packets_sent": s.packets_sent,
                "packets_lost_no_transfer": s.packets_lost_no_transfer, "packets_faulted": s.packets_faulted}

    def cpu_seconds(self) -> float:
        """CPU time of the wire thread so far (the thread's own clock)."""
        if self._thread.is_alive() and self._thread.ident is not None:
            try:
                clock = time.pthread_getcpuclockid(self._thread.ident)
                return self._cpu_done + time.clock_gettime(clock)
            except (OSError, AttributeError):
                return self._cpu_done
        return self._cpu_done

    def close(self, timeout: float = 5.0) -> None:
        with self._cond:
            if self._closed:
                return
            self._closed = True
            self._cond.notify_all()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout)
        self.unplug()

    # -- the wire thread -----------------------------------------------------------------------

    def _main(self) -> None:
        try:
            while True:
                with self._cond:
                    if self._closed:
                        return
                self._run_timers()
                if self.pace == "realtime":
                    now = self.now_mf()
                    for ep in self._eps.values():
                        self._advance_realtime(ep, now)
                    self._sleep_realtime()
                else:
                    busy = False
                    for ep in self._eps.values():
                        busy |= self._advance_unpaced(ep)
                    if not busy:
                        self._sleep_unpaced()
        finally:
            self._cpu_done += time.thread_time()

    def _run_timers(self) -> None:
        due = []
        with self._cond:
            now = time.monotonic()
            while self._timers and self._timers[0][0] <= now:
                due.append(heapq.heappop(self._timers)[2])
        for fn in due:
            fn()

    def _timer_wait(self, limit: float) -> float:
        if self._timers:
            limit = min(limit, max(self._timers[0][0] - time.monotonic(), 0.0))
        return limit

    def _sleep_realtime(self) -> None:
        with self._cond:
            if self._closed:
                return
            now = self.now_mf()
            # With a stream on, lost packets are accounted every 20 ms at least; with nothing on
            # and nothing queued there is nothing to do until a submit or register write wakes us.
            running = any(ep.run is not None for ep in self._eps.values())
            wake = now + (160 if running else 800)
            for ep in self._eps.values():
                if ep.queue:
                    head = ep.queue[0]
                    wake = min(wake, max(ep.cursor, head.earliest_mf) + head.n)
                if ep.events:
                    wake = now
            # Batch: at least 2 ms (one 16-packet transfer) between passes, so one pass usually
            # completes a transfer of each endpoint; completions are then at most ~2 ms late.
            delay = max((wake - now) / MICROFRAMES_PER_S, MIN_PASS_S if wake > now else 0.0)
            delay = self._timer_wait(delay)
            if delay > 0:
                self._cond.wait(delay)

    def _sleep_unpaced(self) -> None:
        with self._cond:
            if self._closed:
                return
            if any(ep.events for ep in self._eps.values()) or any(
                    ep.queue and ep.run is not None for ep in self._eps.values()):
                return
            self._cond.wait(self._timer_wait(0.05))

    def _take_events(self, ep: _Endpoint) -> list[tuple[str, str | None, int | None]]:
        with self._cond:
            events = list(ep.events)
            ep.events.clear()
        return events

    def _apply(self, ep: _Endpoint, kind: str, mode: str | None, at: int) -> None:
        if ep.run is not None:
            ep.run.end()
            ep.run = None
        if kind == "start" and mode is not None:
            ep.runs += 1
            ep.run = _Run(self, ep, MODES[mode], at, ep.runs)
        elif kind == "reset":
            ep.runs = 0
            ep.seq = 0

    def _advance_unpaced(self, ep: _Endpoint) -> bool:
        """Fill queued transfers of one endpoint back to back. True if any work was done."""
        for kind, mode, _ in self._take_events(ep):
            self._apply(ep, kind, mode, ep.cursor)
        if ep.run is None:
            return False
        did = False
        for _ in range(8):  # a few transfers per pass, then give the other endpoint a turn
            with self._cond:
                if ep.events or not ep.queue or self._closed:
                    break
                t = ep.queue.popleft()
                t.state = FILLING
                ep.filling = t
            self._fill(ep, t, ep.cursor)
            ep.cursor += t.n
            did = True
        return did or bool(ep.events)

    def _advance_realtime(self, ep: _Endpoint, now: int) -> None:
        events = self._take_events(ep)
        resets = [i for i, e in enumerate(events) if e[0] == "reset"]
        if resets:
            # A reset (unplug, replug) applies at once and voids the events queued before it.
            events = events[resets[-1] + 1:]
            self._apply(ep, "reset", None, ep.cursor)
        pending = deque(events)
        pass_lag: int | None = None
        while True:
            with self._cond:
                head = ep.queue[0] if ep.queue else None
                if head is not None:
                    start = max(ep.cursor, head.earliest_mf)
                    if start == ep.cursor and ep.cursor + head.n <= now:
                        ep.queue.popleft()
                        head.state = FILLING
                        ep.filling = head
                        take = head
                    else:
                        take = None
                        end = min(start, now)
                else:
                    take = None
                    # Nothing queued: only microframes no credited resubmission could still
                    # claim are lost for sure; the rest is decided when the next submit comes.
                    end = now - ep.lag - LOSS_GRACE_MF
            if take is not None:
                self._emit(ep, ep.cursor, ep.cursor + take.n, take, pending)
                ep.cursor += take.n
                # Measured now, not at the pass's start: a pass can be slow under GIL contention.
                lateness = max(0, self.now_mf() - ep.cursor)
                pass_lag = lateness if pass_lag is None else max(pass_lag, lateness)
                self._finish(ep, take, lateness)
                continue
            if end > ep.cursor:
                self._emit(ep, ep.cursor, end, None, pending)
                ep.cursor = end
                continue
            break
        if pass_lag is not None:
            ep.lag = pass_lag
        # Events later than what was processed wait for the next pass.
        if pending:
            with self._cond:
                ep.events.extendleft(reversed(pending))

    def _emit(self, ep: _Endpoint, a: int, b: int, t: Transfer | None, events: deque) -> None:
        """Microframes [a, b) with their events, into transfer ``t`` (from its first slot) or lost."""
        if t is not None:
            t.desc[:t.n, 1:] = 0
        pos = a
        while pos < b:
            while events and (events[0][2] is None or events[0][2] <= pos):
                kind, mode, _ = events.popleft()
                self._apply(ep, kind, mode, pos)
            end = b
            if events and events[0][2] is not None and events[0][2] < b:
                end = events[0][2]
            if ep.run is not None:
                self._emit_run(ep, pos, end, t, a)
            pos = end

    def _fill(self, ep: _Endpoint, t: Transfer, a: int) -> None:
        self._emit(ep, a, a + t.n, t, deque())
        self._finish(ep, t, None)

    def _finish(self, ep: _Endpoint, t: Transfer, lateness: int | None) -> None:
        """Complete a filled transfer ``lateness`` microframes after its last one passed."""
        with self._cond:
            if not self.plugged or not t.handle.device.alive:
                status = TRANSFER_NO_DEVICE
            elif t.cancel_status is not None:
                status = t.cancel_status
            else:
                status = TRANSFER_COMPLETED
            t.credit = lateness or 0 if status == TRANSFER_COMPLETED else 0
            if status != TRANSFER_COMPLETED:
                # its packets never reach the host: every frame they belong to is faulted
                for record in t.frames:
                    record.faulted = True
            t.state = COMPLETING
            ep.filling = None
            self.ctx.complete([(t, status)])  # under the lock: completions keep the wire's order

    def _emit_run(self, ep: _Endpoint, a: int, b: int, t: Transfer | None, slot0: int) -> None:
        run = ep.run
        stats = ep.stats
        pos = a
        while pos < b:
            frame = run.front()
            if frame.start >= b:
                return
            if frame.start > pos:
                pos = frame.start
            if not frame.published:
                frame.published = True
                self.history.add(frame.record)
                stats.frames_sent += 1
                stats.packets_faulted += frame.plan.faulted_packets
            count = min(frame.w - frame.pos, b - pos)
            if count > 0:
                if t is not None:
                    self._copy(run, frame, frame.pos, count, t, pos - slot0)
                    t.frames.append(frame.record)
                    stats.packets_sent += count
                else:
                    frame.record.faulted = True
                    stats.packets_lost_no_transfer += count
                frame.pos += count
                pos += count
            if frame.pos >= frame.w:
                run.frames.popleft()

    def _copy(self, run: _Run, frame: _Frame, j0: int, count: int, t: Transfer, slot: int) -> None:
        data = run.data(frame)
        lengths = frame.plan.lengths[j0:j0 + count]
        buf = t.buffer_view()
        size = t.uniform
        if size:
            width = min(size, ISO_MAX_PACKET)
            rows = buf[:t.n * size].reshape(t.n, size)
            rows[slot:slot + count, :width] = data[j0:j0 + count, :width]
        else:
            offsets = np.concatenate(([0], np.cumsum(t.lengths)))
            for i in range(count):
                width = min(int(t.lengths[slot + i]), ISO_MAX_PACKET)
                o = int(offsets[slot + i])
                buf[o:o + width] = data[j0 + i, :width]
        if size and size >= ISO_MAX_PACKET:
            t.desc[slot:slot + count, 1] = lengths  # every Kinect packet fits: no overflow possible
        else:
            configured = t.lengths[slot:slot + count]
            t.desc[slot:slot + count, 1] = np.minimum(lengths, configured)
            t.desc[slot:slot + count, 2] = np.where(lengths > configured, TRANSFER_OVERFLOW, 0)


__all__ = ["Wire"]
