"""
Which step a node accepts next, without rclpy.

Lockstep wants exactly the expected step, realtime anything newer than the last one, never
further ahead of the first state than the wall clock since then allows. A refusal is a
:class:`..protocol.messages.Rejected`.
"""
from __future__ import annotations

import math

from ..protocol import messages

#: realtime: how far (s) a state's step may run ahead of the wall-clock time since the first
#: accepted state (covers a first state held up by a stall of the machine)
REALTIME_LEAD = 0.5


def check_step(step, expected, last, lockstep) -> None:
    """
    Check ``step`` against the expected one; raise :class:`messages.Rejected` naming why not.

    Lockstep: ``step`` must be exactly ``expected``; realtime: newer than ``last`` and not
    beyond ``expected`` (None: no bound).
    """
    if step < 0:
        # a realtime node takes its first state as it comes: a negative one made it
        # expect steps the plant would never publish
        raise messages.Rejected('stale', 'header.stamp', f'step {step} is before the '
                                "run's first step, 0")
    if last is not None and step == last:
        raise messages.Rejected('duplicate', 'header.stamp', f'step {step} was already received')
    if last is not None and step < last:
        raise messages.Rejected('stale', 'header.stamp', f'step {step} is older than the last '
                                f'accepted step {last}')
    if lockstep and step != expected:
        if step < expected:
            raise messages.Rejected('stale', 'header.stamp', f'step {step}, expected {expected}')
        raise messages.Rejected('future', 'header.stamp', f'step {step}, expected {expected}')
    if not lockstep and expected is not None and step > expected:
        raise messages.Rejected('future', 'header.stamp', f'step {step} is beyond {expected}')


class ClockLimit:
    """
    Realtime limit: a state no further from the first one than the time since allows.

    Realtime: the plant steps at most once a period, so a state cannot be further from the
    first one than the time since allows; measured from the first, not the last accepted state,
    which forged states could walk forward ``lead`` s at a time.
    """

    def __init__(self, lead=REALTIME_LEAD):
        self.lead = lead
        self.first = None       # (step, monotonic time) of the first state checked

    def check(self, step, now, period) -> None:
        """
        Raise :class:`messages.Rejected` ('future') for a step ahead of the clock.

        The first step checked is taken as it comes.
        """
        if self.first is None:
            self.first = (step, now)
        first_step, first_at = self.first
        limit = first_step + int(math.ceil((now - first_at + self.lead) / period))
        if step > limit:
            raise messages.Rejected(
                'future', 'header.stamp', f'step {step} is ahead of the clock: at most '
                f'{limit}, {now - first_at:.3f} s after the first state (step {first_step})')
