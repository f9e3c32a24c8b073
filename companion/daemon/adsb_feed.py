"""Whether ADS-B traffic reaches the daemon on its link, and saying so when it does not. Pure.

:class:`AdsbFeed` asks what ADSB_VEHICLE interval the autopilot sends on this link
(MAV_CMD_GET_MESSAGE_INTERVAL; ArduCopter's default on a telemetry port is 0), raises it to
``rate_hz`` when it is lower or off (a higher rate the user set is kept), asks again, and says
(``adsb_stream_off``) when the autopilot still sends none; an autopilot that cannot say (MAVSDK, old
firmware) is asked for the rate all the same. It says so too when ADS-B is disabled on the autopilot
(``adsb_disabled``), when the autopilot forwards traffic from less far than the resolver looks
(``adsb_radius_short``), and when no report has come for ``silence_s`` while armed (``adsb_silent``,
once per silence; ``adsb_quiet`` in the log alone when the autopilot said it streams).

It belongs to a :class:`~companion.daemon.session.Session`: its requests go through the session's
tables (the SET_MESSAGE_INTERVAL in ``streams``, the checks in :attr:`AdsbFeed.checks`, both repeated by
the session's tick), and what it says goes out through the session's ``event`` and ``blind`` (counted,
logged, and a STATUSTEXT to the ground station).
"""

from __future__ import annotations

from collections.abc import Callable

from companion.daemon.requests import Request, Requests
from companion.protocol import AdsbVehicle, CommandLong, MessageInterval, message_id
from companion.protocol import constants as C

ADSB_VEHICLE_ID = message_id(AdsbVehicle)


class AdsbFeed:
    """See the module docstring. ``target`` is set once the autopilot is known (:meth:`start`)."""

    def __init__(self, *, rate_hz: float, silence_s: float, stream_setting: str, streams: Requests,
                 event: Callable[..., None], blind: Callable[[str, str, str], None]):
        self.rate_hz, self.silence_s, self.stream_setting = rate_hz, silence_s, stream_setting
        self.streams, self._event, self._blind = streams, event, blind
        self.target: tuple[int, int] | None = None
        self.interval_us: int | None = None  # what the autopilot says it sends us (MESSAGE_INTERVAL)
        self.checks = Requests()  # message id -> GET_MESSAGE_INTERVAL
        self.interval_set = False  # the rate has been asked for
        self.last_report_s: float | None = None  # autopilot time of the last report, or of the watch's start
        self.silence_said = False

    def start(self, target: tuple[int, int]) -> None:
        """The autopilot (found, or rebooted): ask what it sends, from scratch."""
        self.target = target
        self.checks = Requests()
        self.interval_set = False
        self.check_interval()
        self.interval_us = None

    def check_interval(self, msg_id: int = ADSB_VEHICLE_ID) -> None:
        sys, comp = self.target
        self.checks[msg_id] = Request(
            make=lambda: CommandLong(target_system=sys, target_component=comp, command=C.MAV_CMD_GET_MESSAGE_INTERVAL,
                                     confirmation=0, param1=float(msg_id)))

    def set_rate(self) -> None:
        sys, comp = self.target
        us = float(int(1e6 / self.rate_hz))
        self.interval_set = True
        self.streams[ADSB_VEHICLE_ID] = Request(
            make=lambda: CommandLong(target_system=sys, target_component=comp, command=C.MAV_CMD_SET_MESSAGE_INTERVAL,
                                     confirmation=0, param1=float(ADSB_VEHICLE_ID), param2=us))

    def no_interval_answer(self) -> None:
        """The autopilot cannot say what it sends (MAVSDK; old firmware): ask for the rate all the same."""
        if not self.interval_set:
            self.set_rate()

    def interval_refused(self) -> None:
        """GET_MESSAGE_INTERVAL answered with a refusal: as no answer."""
        if self.checks.pop(ADSB_VEHICLE_ID, None):
            self.no_interval_answer()

    def report(self, now_s: float) -> None:
        """An ADSB_VEHICLE came (autopilot time): the silence, if any, is over."""
        self.last_report_s, self.silence_said = now_s, False

    def message_interval(self, rec: MessageInterval, wall_s: float) -> None:
        """ADSB_VEHICLE's interval on this link: asked first, so that a rate the user set higher (ArduPilot sends
        one aircraft per tick) is kept; raised to ``rate_hz`` when lower or off; checked once more after."""
        if rec.message_id != ADSB_VEHICLE_ID or self.checks.pop(rec.message_id, None) is None:
            return
        wanted_us = 1e6 / self.rate_hz
        if not self.interval_set and (rec.interval_us <= 0 or rec.interval_us > wanted_us):
            self._event(wall_s, "adsb_stream_raise", interval_us=rec.interval_us, wanted_us=int(wanted_us))
            self.set_rate()
            return
        self.interval_us = rec.interval_us
        self._event(wall_s, "adsb_stream", interval_us=rec.interval_us)
        if rec.interval_us <= 0:
            self._blind("adsb_stream_off", f"the autopilot sends no ADSB_VEHICLE on this link (interval "
                        f"{rec.interval_us}) although asked: set {self.stream_setting} on the daemon's port",
                        "DAA: NO ADSB_VEHICLE on my link, blind")

    def list_radius(self, radius_m: float, reach_m: float) -> None:
        """ADSB_LIST_RADIUS: traffic is forwarded from within it only; short of the resolver's ``reach_m``: said."""
        if 0 < radius_m < reach_m:
            self._blind("adsb_radius_short", f"the autopilot forwards traffic within ADSB_LIST_RADIUS="
                        f"{radius_m:g} m only, less than the resolver's detection range of {reach_m:g} m: "
                        f"set ADSB_LIST_RADIUS >= {reach_m:g}", f"DAA: ADSB_LIST_RADIUS {radius_m:g}m < {reach_m:g}m")

    def receiver(self, name: str, value: float) -> None:
        """The autopilot's ADS-B receiver parameter (ADSB_TYPE): below 1 it relays nothing: said."""
        if value < 1:
            self._blind("adsb_disabled", f"ADS-B is disabled on the autopilot ({name}={value:g}): it "
                        f"relays no ADSB_VEHICLE; set {name} (1: MAVLink receiver) for traffic to reach us",
                        f"DAA: {name}=0, no ADS-B relayed to us")

    def status(self, adsb_type: float | None, reports: int) -> str:
        """"disabled", "stream_off", "silent", "ok", or "unknown" (nothing said yet); ``adsb_type`` as the
        autopilot says (None: not known), ``reports`` how many ADSB_VEHICLE came."""
        if adsb_type is not None and adsb_type < 1:
            return "disabled"
        if self.interval_us is not None and self.interval_us <= 0:
            return "stream_off"
        if self.silence_said and self.interval_us is None:
            return "silent"
        return "ok" if reports else "unknown"

    def disarmed(self) -> None:
        """Nothing is watched while disarmed: the watch starts again when the vehicle is armed."""
        self.last_report_s = None

    def watch(self, now_s: float | None, status: str, wall_s: float) -> None:
        """While armed: no report for ``silence_s`` (autopilot time ``now_s``) is said, once per silence. The
        watch starts when the vehicle is armed; nothing is watched when the feed is known to be off."""
        if now_s is None or self.silence_s <= 0 or status in ("disabled", "stream_off"):
            return
        if self.last_report_s is None:
            self.last_report_s = now_s
        if not self.silence_said and now_s - self.last_report_s >= self.silence_s:
            self.silence_said = True
            silent_s = now_s - self.last_report_s
            if self.interval_us is not None:  # the autopilot said it streams: an empty sky, most likely
                self._event(wall_s, "adsb_quiet", silent_s=round(silent_s, 1), interval_us=self.interval_us)
            else:
                self._blind("adsb_silent", f"no ADS-B report for {silent_s:.0f} s while armed, and the autopilot "
                            f"cannot say what it streams: no traffic about, or none reaches this link",
                            f"DAA: no ADS-B for {silent_s:.0f}s, check the stream")
