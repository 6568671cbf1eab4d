"""The MAVLink parameter protocol over the vehicle's table (:mod:`autopilot.parameters`).

Only requests targeted at our system id (or 0) and component id (or 0) reach it:

- PARAM_REQUEST_LIST: every PARAM_VALUE, with ``param_index`` and the fixed
  ``param_count``, on the link the request came from, at most ``PARAM_BATCH`` per cycle
  and link (one datagram) so that a list never floods the link, and only while the
  period's GCS budget lasts (what the input left of it; the links take turns at the
  first place) so that it never makes a period overrun; a new request restarts it.
- PARAM_REQUEST_READ by name (``param_index`` -1) or by index: its PARAM_VALUE on the
  link the request came from.  As PX4: an unknown name gets no answer (clients probe
  for optional parameters); an index out of range gets a STATUSTEXT.
- PARAM_SET: always answered with PARAM_VALUE, on every GCS link so that every ground
  station's copy stays current: the new value if accepted, the old one if refused, with
  a STATUSTEXT giving the reason.  An unknown name has no value to answer with; it gets
  the STATUSTEXT only (as PX4).  Integer parameters are read bytewise unless the
  request says REAL32, in which case the float must be integral.
- ``apply: immediate`` parameters are in effect at once; ``apply: on_arm`` ones (the
  controller design) read back at once and take effect at the next arming, when the
  controller is designed again from them (a STATUSTEXT says so when set while armed).
- With a parameter file (``--param-file``) the values that differ from the defaults
  are read at start and saved after every accepted change (atomically).  A file that
  cannot be used (an unknown name, a bad value, a syntax error) leaves every parameter
  at its default, with a warning naming the line; the next save first moves it aside to
  ``FILE.corrupt``.  PREFLIGHT_STORAGE reads, writes or resets it (disarmed only).

Owns: the parameter file, the lists being streamed, the PARAM_SET counters.
Must not: act on what a parameter means: an accepted change is handed to
``on_change(name, apply)``, which the flight controller routes to the module concerned.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.notices import Notices
from autopilot.parameters import ParameterTable
from octo_common.config_files import ConfigError
from octo_common.param_encoding import decode_value

#: PARAM_VALUE messages sent per cycle and link while answering PARAM_REQUEST_LIST.
PARAM_BATCH = 20
PARAM_MESSAGES = (mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST,
                  mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ, mavlink.MAVLINK_MSG_ID_PARAM_SET)


class ParameterServer:
    def __init__(self, table: ParameterTable, notices: Notices, send_all: Callable,
                 is_armed: Callable[[], bool], param_file: str | Path | None = None):
        self.table = table
        self.notices = notices
        self.send_all = send_all
        self.is_armed = is_armed
        self.on_change: Callable[[str, str], None] = lambda name, apply: None
        self.param_file = Path(param_file) if param_file else None
        self._file_corrupt = False
        self._streams: dict = {}       # link -> next index of a PARAM_REQUEST_LIST
        self.sets = {"accepted": 0, "refused": 0}
        if self.param_file is not None:
            self.load_file()

    # ------------------------------------------------------------- protocol
    def value_message(self, key):
        name, value, param_type, index = self.table.wire(key)
        return mavlink.MAVLink_param_value_message(name.encode(), value, param_type,
                                                   self.table.count, index)

    def publish(self, name: str) -> None:
        """An unsolicited PARAM_VALUE on every GCS link (a value the vehicle changed)."""
        self.send_all(self.value_message(name))

    def stream(self, within_budget: Callable[[], bool] = lambda: True) -> None:
        """The next batch of every PARAM_REQUEST_LIST in progress: each PARAM_VALUE is
        encoded only while ``within_budget()`` (the period's GCS budget) says so."""
        if not self._streams:
            return
        count = self.table.count
        for link, start in list(self._streams.items()):
            end = min(start + PARAM_BATCH, count)
            frames = []
            index = start
            while index < end and within_budget():
                frames.append(link.pack(self.value_message(index)))
                index += 1
            if not frames:
                break                   # the budget is spent: the rest waits
            link.send_bytes(b"".join(frames))
            del self._streams[link]     # re-inserted last: the next link goes first
            if index < count:
                self._streams[link] = index

    def handle(self, link, msg) -> None:
        mid = msg.get_msgId()
        table = self.table
        if mid == mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
            self._streams[link] = 0
        elif mid == mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
            if msg.param_index < 0:
                if msg.param_id in table:
                    link.send(self.value_message(msg.param_id))
            elif msg.param_index < table.count:
                link.send(self.value_message(msg.param_index))
            else:
                self.notices.say(f"no parameter at index {msg.param_index} "
                                 f"(there are {table.count})", mavlink.MAV_SEVERITY_WARNING)
        else:
            self._set(msg)

    def _refused(self, text: str) -> None:
        self.sets["refused"] += 1
        self.notices.say(text, mavlink.MAV_SEVERITY_WARNING)

    def _set(self, msg) -> None:
        name = msg.param_id
        table = self.table
        if name not in table:
            self._refused(f"unknown parameter {name}")
            return
        defn = table.definition(name)
        before = table.get(name)
        if defn.apply == "live" and table.get("FDI_MODE") != 2:
            self._refused(f"{name}: read-only unless FDI_MODE is 2 (manual)")
            self.publish(name)
            return
        try:
            value = decode_value(msg.param_value, msg.param_type)
        except ValueError:
            ok, reason = False, f"unsupported type {msg.param_type}"
        else:
            ok, _, reason = table.set(name, value)
        if not ok:
            self._refused(f"{name}: {reason}")
        else:
            self.sets["accepted"] += 1
        if ok and table.get(name) != before:
            self.on_change(name, defn.apply)
            if defn.apply == "on_arm" and self.is_armed():
                self.notices.say(f"{name} will apply at the next arming",
                                 mavlink.MAV_SEVERITY_NOTICE)
            if self.param_file is not None:
                self.save_file()        # before the echo: a GCS that has it finds the file
        self.publish(name)

    # ---------------------------------------------------------------- storage
    def storage_command(self, param1: float) -> int:
        """PREFLIGHT_STORAGE param1: 0 read the parameter file, 1 write it, 2 reset every
        parameter to its default (and write the file).  Disarmed only."""
        if self.is_armed():
            self.notices.say("parameter storage refused: armed", mavlink.MAV_SEVERITY_WARNING)
            return mavlink.MAV_RESULT_DENIED
        if param1 not in (0.0, 1.0, 2.0):
            return mavlink.MAV_RESULT_DENIED
        if param1 == 2.0:
            self.table.reset()
            self.on_change("", "immediate")
            self.notices.say("parameters reset to their defaults")
        if self.param_file is None:
            if param1 == 2.0:
                return mavlink.MAV_RESULT_ACCEPTED
            self.notices.say("no parameter file (start with --param-file)",
                             mavlink.MAV_SEVERITY_WARNING)
            return mavlink.MAV_RESULT_FAILED
        if param1 == 0.0:
            self.table.reset()
            self.load_file()
            self.on_change("", "immediate")
            return mavlink.MAV_RESULT_FAILED if self._file_corrupt \
                else mavlink.MAV_RESULT_ACCEPTED
        self.save_file()
        return mavlink.MAV_RESULT_ACCEPTED

    def load_file(self) -> None:
        try:
            changed = self.table.load(self.param_file)
        except ConfigError as err:
            self._file_corrupt = True
            print(f"octo-autopilot: warning: parameter file not used: {err}; every "
                  f"parameter is at its default", file=sys.stderr, flush=True)
            self.notices.statustext("parameter file unusable: all defaults",
                                    mavlink.MAV_SEVERITY_CRITICAL)
            return
        if changed:
            self.notices.line(f"parameters from {self.param_file}: {', '.join(changed)}")

    def save_file(self) -> None:
        path = self.param_file
        try:
            if self._file_corrupt and path.exists():
                os.replace(path, f"{path}.corrupt")
                self.notices.say(f"the unusable parameter file is kept as {path}.corrupt",
                                 mavlink.MAV_SEVERITY_WARNING,
                                 status="bad parameter file moved aside")
            self._file_corrupt = False
            self.table.save(path)
        except OSError as exc:
            self.notices.say(f"cannot save the parameters to {path}: {exc.strerror or exc}",
                             mavlink.MAV_SEVERITY_ERROR, status="parameters not saved")
