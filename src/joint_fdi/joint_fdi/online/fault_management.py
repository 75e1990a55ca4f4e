"""Fault management (thesis 2.2 step 3): from the isolation verdict to a counteraction.

A :class:`ReactionPolicy` (``config/fdi_reactions.yaml``, :func:`load_policy`) maps each FDI
verdict (:data:`joint_fdi.core.isolation.COMPONENTS`, ``''`` = no fault) to an action of
:data:`ACTIONS`, in order of severity:

- ``none``: nothing (the verdict ``''`` always);
- ``warn``: the controller carries on, the verdict is reported;
- ``tolerate_motor_encoder``: the torque controller runs on the analytical redundancy of the
  motor position, ``theta_m^ = N (q + tau_J / K)`` (thesis eq. 5.49), instead of the encoder;
- ``safe_stop``: controlled braking for ``safe_stop.brake_s``, then the inverter off.

A verdict the file does not list gets the ``default`` rule (a component added to the FDI later
is never silently ignored).  A set verdict (``power_source|bus_voltage_sensor``: the
isolation cannot tell its members apart) stops safely only when every member calls for a
stop, and tolerates a sensor only when the set is that sensor alone
(:meth:`ReactionPolicy.rule`).  ``while_tolerating`` overrides rules while the motor encoder is
tolerated: the estimate needs q and tau_J, so losing one of them then calls for a stop.

:class:`Supervisor` turns a stream of verdicts into actions: a verdict's action is taken once
the verdict has persisted for its rule's ``confirm_s`` (a transient verdict is not acted on);
``safe_stop`` is latched for good, ``tolerate_motor_encoder`` when ``latch_tolerate`` is set;
the action is the most severe of the latched one and the confirmed one of the current verdict.
Pure and deterministic (no rclpy, no clock: the caller passes the plant time).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
import math
from pathlib import Path
import re
from types import MappingProxyType
from typing import Any

import yaml

from joint_fdi.core.isolation import members
from joint_msgs_py.names import FDI_ACTIONS as ACTIONS

SEVERITY = {a: i for i, a in enumerate(ACTIONS)}
_VERDICT = re.compile(r'^[a-z][a-z0-9_]*(:[a-z][a-z0-9_]*)?$')
_EPS_S = 1e-9
TOP_KEY = 'fdi_reactions'


class ReactionError(ValueError):
    """A reaction policy is invalid, or the supervisor was misused; the message names the field."""


@dataclass(frozen=True)
class Rule:
    """What one verdict calls for: ``action`` once the verdict persisted ``confirm_s`` (s)."""

    action: str
    confirm_s: float = 0.0

    def __post_init__(self) -> None:
        if self.action not in SEVERITY:
            raise ReactionError(f'action {self.action!r} is not one of {", ".join(ACTIONS)}')
        if not (isinstance(self.confirm_s, (int, float)) and math.isfinite(self.confirm_s)
                and 0.0 <= self.confirm_s <= 60.0):
            raise ReactionError(f'confirm_s must be 0..60 s, got {self.confirm_s!r}')


@dataclass(frozen=True)
class SafeStop:
    """The safe stop: brake, ramp the reference velocity to zero, then switch the inverter off.

    Braking lasts ``brake_s`` (s), the reference velocity ramps to zero in ``ramp_s`` (s), the
    motor torque is limited to ``brake_torque_nm`` (N m); then the inverter is switched off.
    """

    brake_s: float = 0.3
    ramp_s: float = 0.15
    brake_torque_nm: float = 0.8

    def __post_init__(self) -> None:
        for name in ('brake_s', 'ramp_s', 'brake_torque_nm'):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ReactionError(f'safe_stop.{name} must be a finite number, got {v!r}')
        if not 0.0 <= self.brake_s <= 60.0:
            raise ReactionError(f'safe_stop.brake_s must be 0..60 s, got {self.brake_s!r}')
        if not 0.0 <= self.ramp_s <= self.brake_s:
            raise ReactionError(f'safe_stop.ramp_s must be 0..brake_s ({self.brake_s} s), got '
                                f'{self.ramp_s!r}')
        if not 0.0 < self.brake_torque_nm <= 1000.0:
            raise ReactionError(f'safe_stop.brake_torque_nm must be > 0 and <= 1000 N m, got '
                                f'{self.brake_torque_nm!r}')

    def values(self) -> dict:
        """The braking values as the action message carries them."""
        return {'brake_s': float(self.brake_s), 'ramp_s': float(self.ramp_s),
                'brake_torque_nm': float(self.brake_torque_nm)}


@dataclass(frozen=True)
class ReactionPolicy:
    """Verdict -> rule, with a default, overrides while tolerating, and the safe stop."""

    rules: Mapping[str, Rule] = field(default_factory=lambda: MappingProxyType({}))
    default: Rule = Rule('warn', 0.0)
    while_tolerating: Mapping[str, Rule] = field(default_factory=lambda: MappingProxyType({}))
    latch_tolerate: bool = True
    safe_stop: SafeStop = SafeStop()
    source: str = ''

    def __post_init__(self) -> None:
        for section in ('rules', 'while_tolerating'):
            table = getattr(self, section)
            for verdict, rule in table.items():
                _check_verdict(f'{section}.{verdict}', verdict)
                if not isinstance(rule, Rule):
                    raise ReactionError(f'{section}.{verdict}: not a Rule')
            object.__setattr__(self, section, MappingProxyType(dict(table)))
        if not isinstance(self.latch_tolerate, bool):
            raise ReactionError(f'latch_tolerate must be true or false, got '
                                f'{self.latch_tolerate!r}')

    def rule(self, verdict: str, tolerating: bool = False) -> Rule:
        """The rule for ``verdict`` ('' = no fault: ``none``); overrides while tolerating.

        A set verdict (``a|b``, :func:`joint_fdi.core.isolation.members`) that the file does
        not list as such acts on what its members share: ``safe_stop`` only when every member
        calls for it; otherwise the least severe member action, where tolerating a sensor
        counts as ``warn`` (a sensor is switched out only when the set is that sensor alone).
        Its confirmation is the longest of its members'.
        """
        if not verdict:
            return Rule('none', 0.0)
        if tolerating and verdict in self.while_tolerating:
            return self.while_tolerating[verdict]
        if verdict in self.rules:
            return self.rules[verdict]
        ms = members(verdict)
        if len(ms) <= 1:
            return self.rules.get(ms[0] if ms else verdict, self.default)
        each = [self.rule(m, tolerating) for m in ms]
        acts = ['warn' if r.action.startswith('tolerate') else r.action for r in each]
        action = min(acts, key=SEVERITY.__getitem__)
        return Rule(action, max(r.confirm_s for r in each))

    def to_dict(self, confirm_s: float | None = None) -> dict:
        """The policy as the YAML file's mapping (every rule with its confirmation time)."""
        def one(r: Rule) -> dict:
            return {'action': r.action, 'confirm_s': float(r.confirm_s)}
        return {TOP_KEY: {
            'latch_tolerate': self.latch_tolerate, 'default': one(self.default),
            'safe_stop': self.safe_stop.values(),
            'rules': {v: one(r) for v, r in self.rules.items()},
            'while_tolerating': {v: one(r) for v, r in self.while_tolerating.items()}}}


def _check_verdict(where: str, verdict: Any) -> None:
    if not isinstance(verdict, str) or not _VERDICT.match(verdict):
        raise ReactionError(f'{where}: verdict names are lower-case identifiers, optionally '
                            f"'<kind>:<name>' (e.g. comm:motor_encoder), got {verdict!r}")


def _rule(where: str, raw: Any, confirm_default: float) -> Rule:
    if isinstance(raw, str):
        raw = {'action': raw}
    if not isinstance(raw, dict):
        raise ReactionError(f'{where}: expected {{action: ..., confirm_s: ...}}, got {raw!r}')
    unknown = sorted(set(raw) - {'action', 'confirm_s'})
    if unknown:
        raise ReactionError(f'{where}: unknown field {unknown[0]!r} (fields: action, confirm_s)')
    if 'action' not in raw:
        raise ReactionError(f'{where}: missing field action')
    try:
        return Rule(raw['action'], raw.get('confirm_s', confirm_default))
    except ReactionError as err:
        raise ReactionError(f'{where}: {err}') from None


def policy_from_dict(data: Mapping[str, Any], source: str = '') -> ReactionPolicy:
    """A policy from the file's mapping (top-level key ``fdi_reactions``)."""
    if not isinstance(data, Mapping) or TOP_KEY not in data:
        raise ReactionError(f'{source or "policy"}: expected a mapping with top-level key '
                            f'{TOP_KEY!r}')
    d = data[TOP_KEY]
    src = source or 'policy'
    if not isinstance(d, Mapping):
        raise ReactionError(f'{src}: {TOP_KEY} must be a mapping')
    known = {'confirm_s', 'latch_tolerate', 'default', 'safe_stop', 'rules', 'while_tolerating'}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ReactionError(f'{src}: unknown field {unknown[0]!r} (fields: '
                            f'{", ".join(sorted(known))})')
    for name in ('rules', 'default'):
        if name not in d:
            raise ReactionError(f'{src}: missing field {name}')
    confirm = d.get('confirm_s', 0.0)
    try:
        Rule('none', confirm)
    except ReactionError as err:
        raise ReactionError(f'{src}: {err}') from None
    tables = {}
    for section in ('rules', 'while_tolerating'):
        raw = d.get(section) or {}
        if not isinstance(raw, Mapping):
            raise ReactionError(f'{src}: {section} must map verdicts to rules')
        table = {}
        for verdict, rule in raw.items():
            _check_verdict(f'{src}: {section}', verdict)
            table[verdict] = _rule(f'{src}: {section}.{verdict}', rule, confirm)
        tables[section] = table
    if '' in tables['rules']:
        raise ReactionError(f'{src}: the empty verdict (no fault) is always none')
    stop = d.get('safe_stop') or {}
    if not isinstance(stop, Mapping):
        raise ReactionError(f'{src}: safe_stop must be a mapping')
    unknown = sorted(set(stop) - {'brake_s', 'ramp_s', 'brake_torque_nm'})
    if unknown:
        raise ReactionError(f'{src}: safe_stop: unknown field {unknown[0]!r}')
    try:
        return ReactionPolicy(rules=tables['rules'],
                              default=_rule(f'{src}: default', d['default'], confirm),
                              while_tolerating=tables['while_tolerating'],
                              latch_tolerate=d.get('latch_tolerate', True),
                              safe_stop=SafeStop(**stop), source=source)
    except ReactionError as err:
        msg = str(err)
        raise ReactionError(msg if msg.startswith(src) else f'{src}: {msg}') from None


def default_policy_path() -> Path:
    """The shipped ``config/fdi_reactions.yaml``."""
    return Path(str(resources.files('joint_fdi') / 'config' / 'fdi_reactions.yaml'))


def load_policy(path: str | Path | None = None) -> ReactionPolicy:
    """Load a policy file (``None``: the shipped one); :class:`ReactionError` names the field."""
    p = Path(path) if path is not None else default_policy_path()
    try:
        text = p.read_text()
    except OSError as err:
        raise ReactionError(f'cannot read reaction policy {p}: {err}') from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ReactionError(f'{p}: not valid YAML: {err}') from None
    return policy_from_dict(data, str(p))


def off_policy() -> ReactionPolicy:
    """A policy that never acts (every verdict ``none``): the open loop with a supervisor."""
    return ReactionPolicy(default=Rule('none', 0.0), source='off')


@dataclass(frozen=True)
class Decision:
    """The supervisor's state after a step: the action and why."""

    action: str
    verdict: str            # the verdict the action answers ('' for none)
    since_s: float          # plant time the verdict began (s); NaN for none
    at_s: float             # plant time the action was taken (s); NaN for none


NO_DECISION = Decision('none', '', math.nan, math.nan)


class Supervisor:
    """Verdicts in, actions out: confirmation time, latching, escalation while tolerating."""

    def __init__(self, policy: ReactionPolicy) -> None:
        self.policy = policy
        self.reset()

    def reset(self) -> None:
        """Back to ``none``, nothing latched."""
        self._t = -math.inf
        self._verdict = ''
        self._since = -math.inf
        self._latched = NO_DECISION
        self.decision = NO_DECISION
        #: every change of action: (t, action, verdict)
        self.history: list[tuple[float, str, str]] = []

    @property
    def action(self) -> str:
        """The action of the last step."""
        return self.decision.action

    def step(self, t: float, verdict: str) -> str:
        """The action at plant time ``t`` (s, non-decreasing) for the current ``verdict``."""
        if not math.isfinite(t):
            raise ReactionError(f'plant time must be finite, got {t!r}')
        if t < self._t:
            raise ReactionError(f'plant time went back from {self._t!r} s to {t!r} s')
        self._t = t
        verdict = verdict or ''
        if verdict != self._verdict:
            self._verdict, self._since = verdict, t
        tolerating = self._latched.action == 'tolerate_motor_encoder' or \
            self.decision.action == 'tolerate_motor_encoder'
        rule = self.policy.rule(verdict, tolerating)
        if rule.action != 'none' and t - self._since >= rule.confirm_s - _EPS_S:
            wanted = Decision(rule.action, verdict, self._since, t)
        else:
            wanted = NO_DECISION
        latch = wanted.action == 'safe_stop' or (
            wanted.action == 'tolerate_motor_encoder' and self.policy.latch_tolerate)
        if latch and SEVERITY[wanted.action] > SEVERITY[self._latched.action]:
            self._latched = wanted
        new = wanted if SEVERITY[wanted.action] > SEVERITY[self._latched.action] \
            else self._latched
        if new.action != self.decision.action or new.verdict != self.decision.verdict:
            if new.action == self.decision.action and new.action != 'none' \
                    and new is not self._latched:
                # the same action for another verdict: keep when it was first taken
                new = Decision(new.action, new.verdict, new.since_s, self.decision.at_s)
            if new.action != self.decision.action:
                self.history.append((t, new.action, new.verdict))
            self.decision = new
        return self.decision.action
