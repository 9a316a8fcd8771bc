"""Does the supply give the pressure the cascade asks for? (no FMI)

The controller clips p_ref to its own `supply_pressure`, but the rig's supply may be lower
(a regulator set to 5 bar g under a controller told 6). Then a muscle asked for more than
the supply stalls below p_ref with its inlet valve open. `SupplyMonitor` reports that,
once: PAM i's inlet open on every sample for `STALL_TIME`, p_ref above the measured pressure
by more than `STALL_ERROR` throughout, and the pressure risen by less than `STALL_RISE`.
"""
from __future__ import annotations

#: how long the inlet stays open without effect before the monitor reports [s]
STALL_TIME = 0.2
#: p_ref - p that counts as asking for more [bar]
STALL_ERROR = 0.1
#: largest pressure rise over STALL_TIME of a stalled muscle [bar]
STALL_RISE = 0.02


class SupplyMonitor:
    """Watches both muscles for a supply that cannot reach p_ref (module docstring).

    Parameters
    ----------
    sample_time : float
        Controller sample time [s].
    supply_pressure : float
        The controller's gauge supply [bar] (named in the message).
    """

    def __init__(self, sample_time: float, supply_pressure: float) -> None:
        self.samples = max(2, int(round(STALL_TIME / sample_time)))
        self.supply_pressure = supply_pressure
        self.reset()

    def reset(self) -> None:
        self.warned = False
        self.streak = [0.0, 0.0]            # samples in the current stall candidate
        self.streak_start = [0.0, 0.0]      # measured pressure when it began [bar]

    def get_state(self) -> list:
        return [float(self.warned), *self.streak, *self.streak_start]

    def set_state(self, state) -> None:
        self.warned = bool(state[0])
        self.streak = [float(v) for v in state[1:3]]
        self.streak_start = [float(v) for v in state[3:5]]

    STATE_SIZE = 5

    def observe(self, pam: int, reference: float, measured: float, inlet_duty: float):
        """One sample of PAM `pam` (0 or 1): p_ref and measured pressure [bar g], inlet duty.

        Returns
        -------
        str or None
            The warning, the first time a stall is seen.
        """
        if inlet_duty > 0.0 and reference - measured > STALL_ERROR:
            if self.streak[pam] == 0:
                self.streak_start[pam] = measured
            self.streak[pam] += 1
        else:
            self.streak[pam] = 0
        if self.warned or self.streak[pam] < self.samples:
            return None
        if measured - self.streak_start[pam] >= STALL_RISE:
            self.streak[pam] = 0
            return None
        self.warned = True
        return (f"PAM {pam + 1} stalls at {measured:.3f} bar g below p_ref = {reference:.3f} bar g with its inlet "
                f"open for {STALL_TIME:g} s: the supply seems to give less than the {self.supply_pressure:g} bar g "
                "the controller assumes (parameter supply_pressure; reported once)")
