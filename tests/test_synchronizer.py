"""StampSynchronizer: the stamp pairing rules of harpy_msgs_py.synchronizer, without ROS.

Every expectation here follows from the rules in the module docstring."""

import itertools
import random
from collections import Counter

import pytest

from harpy_msgs_py.synchronizer import Match, StampSynchronizer

T = 2_000_000                       # one 500 Hz tick, ns
LEG = ('joints', 'odom', 'com', 'footstep')
GRID = 5                            # footsteps at 100 Hz: every 5th tick


def on_grid(name, stamp):
    return name != 'footstep' or stamp % (GRID * T) == 0


def offer_tick(sync, stamp, names=LEG, order=None):
    """Offer one sample per name at ``stamp`` (the sample is (name, stamp)); the match, if any,
    must come from the last offer only."""
    results = [sync.offer(name, stamp, (name, stamp)) for name in (order or names)]
    assert all(result is None for result in results[:-1])
    return results[-1]


def expected(stamp, samples, restarted=False):
    return Match(stamp, samples, restarted)


def own(stamp, names=LEG):
    return {name: (name, stamp) for name in names}


# ------------------------------------------------------------------------------ exact: pairing

def test_every_arrival_order_of_one_tick_matches_once_on_the_completing_offer():
    for order in itertools.permutations(LEG):
        sync = StampSynchronizer(LEG, 'joints')
        match = offer_tick(sync, 3 * T, order=order)
        assert match == expected(3 * T, own(3 * T))
        assert list(match.samples) == list(LEG)          # input order, whatever the arrival order
        assert not sync.counters
        assert sync.pending_counts() == dict.fromkeys(LEG, 0)
        assert sync.last_stamp_ns == 3 * T and sync.matches == 1 and sync.restarts == 0


def test_two_ticks_interleaved_in_per_topic_order_match_in_stamp_order():
    # Each topic delivers in order (its t1 sample before its t2 sample); any interleaving of the
    # topics completes t1 first (on its last sample) and then t2, and nothing is counted.
    names = ('imu', 'joints', 'stance')
    items = [(name, stamp) for stamp in (T, 2 * T) for name in names]
    orders = [order for order in itertools.permutations(items)
              if all(order.index((name, T)) < order.index((name, 2 * T)) for name in names)]
    assert len(orders) == 90                             # 6! / 2^3
    for order in orders:
        sync = StampSynchronizer(names, 'joints')
        results = [sync.offer(name, stamp, (name, stamp)) for name, stamp in order]
        last_of = {stamp: max(i for i, item in enumerate(order) if item[1] == stamp)
                   for stamp in (T, 2 * T)}
        assert [i for i, result in enumerate(results) if result is not None] == [last_of[T], last_of[2 * T]]
        assert results[last_of[T]] == expected(T, own(T, names))
        assert results[last_of[2 * T]] == expected(2 * T, own(2 * T, names))
        assert not sync.counters


def test_a_newer_tick_completing_first_discards_the_older_incomplete_one_as_dropped():
    sync = StampSynchronizer(('imu', 'joints'), 'joints')
    assert sync.offer('imu', T, 'imu1') is None
    assert sync.offer('joints', 2 * T, 'j2') is None
    assert sync.offer('imu', 2 * T, 'imu2') == expected(2 * T, {'imu': 'imu2', 'joints': 'j2'})
    assert sync.counters == Counter({'imu.dropped': 1})   # stale pending entry older than a match
    assert sync.pending_counts() == {'imu': 0, 'joints': 0}


def test_pending_samples_of_a_later_tick_are_kept_through_a_match():
    sync = StampSynchronizer(('imu', 'joints'), 'joints')
    sync.offer('imu', 2 * T, 'imu2')
    sync.offer('joints', T, 'j1')
    assert sync.offer('imu', T, 'imu1') == expected(T, {'imu': 'imu1', 'joints': 'j1'})
    assert sync.pending_counts() == {'imu': 1, 'joints': 0}
    assert sync.offer('joints', 2 * T, 'j2') == expected(2 * T, {'imu': 'imu2', 'joints': 'j2'})
    assert not sync.counters


# ------------------------------------------------------------------------------ exact: duplicates

def test_a_second_pending_sample_of_a_stamp_is_a_duplicate_and_the_first_is_kept():
    sync = StampSynchronizer(('imu', 'joints'), 'joints')
    assert sync.offer('imu', T, 'first') is None
    assert sync.offer('imu', T, 'second') is None
    assert sync.counters == Counter({'imu.duplicate': 1})
    assert sync.offer('joints', T, 'j') == expected(T, {'imu': 'first', 'joints': 'j'})


def test_samples_with_the_stamp_of_the_last_match_are_duplicates():
    sync = StampSynchronizer(LEG, 'joints')
    offer_tick(sync, T)
    for name in LEG:
        assert sync.offer(name, T, 'again') is None
    assert sync.counters == Counter({f'{name}.duplicate': 1 for name in LEG})
    assert sync.pending_counts() == dict.fromkeys(LEG, 0)   # rejected, not stored
    assert offer_tick(sync, 2 * T) == expected(2 * T, own(2 * T))


# ------------------------------------------------------------------------------ exact: max_pending

def test_beyond_max_pending_the_oldest_stamp_is_dropped():
    sync = StampSynchronizer(('imu', 'joints'), 'joints', max_pending=3)
    for k in (4, 1, 5, 2):                # arrival order differs from stamp order
        assert sync.offer('joints', k * T, k) is None
    assert sync.counters == Counter({'joints.dropped': 1})   # stamp 1 went when the 4th arrived
    assert sync.pending_counts() == {'imu': 0, 'joints': 3}
    assert sync.offer('imu', T, 'imu1') is None              # its partner is gone
    assert sync.offer('joints', 3 * T, 3) is None
    assert sync.counters == Counter({'joints.dropped': 2})   # stamp 2 (the oldest of 2, 4, 5, 3)
    assert sync.offer('imu', 4 * T, 'imu4') == expected(4 * T, {'imu': 'imu4', 'joints': 4})
    # imu 1 and joints 3 were older than the match: dropped; joints 5 stays pending.
    assert sync.counters == Counter({'joints.dropped': 3, 'imu.dropped': 1})
    assert sync.pending_counts() == {'imu': 0, 'joints': 1}


def test_max_pending_per_input_and_an_overflow_can_drop_the_sample_just_offered():
    sync = StampSynchronizer(('imu', 'joints'), 'joints', max_pending={'imu': 1, 'joints': 2})
    sync.offer('imu', 5 * T, 'imu5')
    assert sync.offer('imu', 4 * T, 'imu4') is None          # older than the one pending: dropped
    assert sync.counters == Counter({'imu.dropped': 1})
    assert sync.offer('joints', 4 * T, 'j4') is None         # no match: imu 4 is gone
    assert sync.offer('joints', 5 * T, 'j5') == expected(5 * T, {'imu': 'imu5', 'joints': 'j5'})
    assert sync.counters == Counter({'imu.dropped': 1, 'joints.dropped': 1})


# ------------------------------------------------------------------------------ exact: out of order

def test_a_single_sample_older_than_the_last_match_is_out_of_order_when_discarded():
    sync = StampSynchronizer(('imu', 'joints'), 'joints')
    offer_tick(sync, 5 * T, ('imu', 'joints'))
    assert sync.offer('imu', 3 * T, 'late') is None          # stored: it might start a restart set
    assert sync.pending_counts() == {'imu': 1, 'joints': 0}
    assert not sync.counters
    match = offer_tick(sync, 6 * T, ('imu', 'joints'))
    assert match == expected(6 * T, own(6 * T, ('imu', 'joints')))
    assert sync.counters == Counter({'imu.out_of_order': 1})
    assert sync.restarts == 0


def test_an_out_of_order_sample_dropped_by_overflow_counts_as_out_of_order():
    sync = StampSynchronizer(('imu', 'joints'), 'joints', max_pending=2)
    offer_tick(sync, 5 * T, ('imu', 'joints'))
    sync.offer('imu', 2 * T, 'late')
    sync.offer('imu', 7 * T, 'imu7')
    sync.offer('imu', 8 * T, 'imu8')                         # third pending: the oldest (2) goes
    assert sync.counters == Counter({'imu.out_of_order': 1})
    sync.offer('imu', 9 * T, 'imu9')                         # then 7, which was in order
    assert sync.counters == Counter({'imu.out_of_order': 1, 'imu.dropped': 1})


def test_incomplete_old_ticks_count_out_of_order_and_newer_unmatched_ones_dropped():
    sync = StampSynchronizer(('imu', 'joints'), 'joints')
    offer_tick(sync, 5 * T, ('imu', 'joints'))
    sync.offer('joints', 4 * T, 'old')    # older than the last match on arrival
    sync.offer('joints', 6 * T, 'new')    # newer, never completed
    offer_tick(sync, 7 * T, ('imu', 'joints'))
    assert sync.counters == Counter({'joints.out_of_order': 1, 'joints.dropped': 1})


# ------------------------------------------------------------------------------ exact: restarts

def test_sim_reset_stamps_restart_from_zero():
    est = ('imu', 'joints')
    sync = StampSynchronizer(est, 'joints')
    for k in range(1, 6):
        assert offer_tick(sync, k * T, est) == expected(k * T, own(k * T, est))
    sync.offer('imu', 6 * T, 'old timeline')        # tick 6 was published just before the reset
    # New timeline: tick 0, in either order.
    assert sync.offer('joints', 0, ('joints', 0)) is None
    match = sync.offer('imu', 0, ('imu', 0))
    assert match == expected(0, own(0, est), restarted=True)
    assert sync.counters == Counter({'imu.dropped': 1})   # the old timeline's leftover
    assert sync.pending_counts() == {'imu': 0, 'joints': 0}
    assert sync.restarts == 1 and sync.last_stamp_ns == 0
    for k in range(1, 8):                                  # the new timeline runs on normally
        assert offer_tick(sync, k * T, est) == expected(k * T, own(k * T, est))
    assert sync.restarts == 1 and sync.matches == 13


def test_restart_discards_every_other_pending_sample_newer_ones_too():
    sync = StampSynchronizer(LEG, 'joints')
    offer_tick(sync, 10 * T)
    sync.offer('odom', 11 * T, 'old')         # newer than the last match: in order, then dropped
    sync.offer('com', 12 * T, 'old')
    sync.offer('footstep', 4 * T, 'odd')      # older than the last match: out of order
    match = offer_tick(sync, 2 * T, order=('com', 'joints', 'footstep', 'odom'))
    assert match == expected(2 * T, own(2 * T), restarted=True)
    assert sync.counters == Counter({'odom.dropped': 1, 'com.dropped': 1, 'footstep.out_of_order': 1})
    assert sync.pending_counts() == dict.fromkeys(LEG, 0)


def test_a_reset_with_old_samples_in_flight_restarts_once_on_the_first_complete_new_tick():
    # Lockstep leg controller waiting for tick 20 when the sim resets: joints 20 and odom 20 of
    # the old timeline are pending or still in flight on their topics, ahead of the new samples.
    sync = StampSynchronizer(LEG, 'joints')
    offer_tick(sync, 19 * T)
    assert sync.offer('joints', 20 * T, 'old') is None
    assert sync.offer('joints', 0, ('joints', 0)) is None      # the reset: new tick 0
    assert sync.offer('odom', 20 * T, 'old') is None           # in flight before odom 0
    assert sync.offer('odom', 0, ('odom', 0)) is None
    assert sync.offer('com', 0, ('com', 0)) is None
    match = sync.offer('footstep', 0, ('footstep', 0))
    assert match == expected(0, own(0), restarted=True)
    assert sync.counters == Counter({'joints.dropped': 1, 'odom.dropped': 1})
    assert offer_tick(sync, T) == expected(T, own(T))
    assert sync.restarts == 1


def test_a_reset_right_after_tick_zero_is_no_restart():
    # The documented edge: new tick 0 samples have the last match's stamp, so they are duplicates.
    sync = StampSynchronizer(('imu', 'joints'), 'joints')
    offer_tick(sync, 0, ('imu', 'joints'))
    assert offer_tick(sync, 0, ('imu', 'joints')) is None
    assert sync.counters == Counter({'imu.duplicate': 1, 'joints.duplicate': 1})
    assert sync.restarts == 0


def test_restart_forgets_the_last_samples_of_inputs_not_required():
    # The estimator: IMU and joints every tick, the stance foot whenever it changes (optional).
    sync = StampSynchronizer(('imu', 'joints', 'stance'), 'joints',
                             required=lambda name, stamp: name != 'stance')
    sync.offer('stance', 0, 'left')
    assert offer_tick(sync, 3 * T, ('imu', 'joints')).samples['stance'] == 'left'
    assert offer_tick(sync, 4 * T, ('imu', 'joints')).samples['stance'] == 'left'
    match = offer_tick(sync, 0, ('imu', 'joints'))         # sim reset
    assert match.restarted and match.samples == {'imu': ('imu', 0), 'joints': ('joints', 0),
                                                 'stance': None}
    # The new timeline's stance foot (stamped 0, answering tick 0) arrives after the match at 0.
    assert sync.offer('stance', 0, 'right') is None
    assert offer_tick(sync, T, ('imu', 'joints')).samples['stance'] == 'right'
    assert not sync.counters


def test_restart_takes_a_pending_sample_of_an_input_not_required():
    sync = StampSynchronizer(('imu', 'joints', 'stance'), 'joints',
                             required=lambda name, stamp: name != 'stance')
    sync.offer('stance', 2 * T, 'old')
    offer_tick(sync, 8 * T, ('imu', 'joints'))
    sync.offer('stance', 0, 'new')            # older than the last match: kept pending
    match = offer_tick(sync, T, ('joints', 'imu'))
    assert match.restarted and match.samples['stance'] == 'new'
    assert not sync.counters


# ------------------------------------------------------------------------------ exact: required on a grid

def test_grid_footstep_arriving_before_the_trigger():
    sync = StampSynchronizer(LEG, 'joints', required=on_grid)
    assert sync.offer('footstep', 0, 'step0') is None
    assert sync.offer('odom', 0, 'o0') is None
    assert sync.offer('com', 0, 'c0') is None
    assert sync.offer('joints', 0, 'j0') == expected(0, {'joints': 'j0', 'odom': 'o0', 'com': 'c0',
                                                         'footstep': 'step0'})


def test_grid_footstep_arriving_after_the_trigger_completes_the_tick():
    sync = StampSynchronizer(LEG, 'joints', required=on_grid)
    for name in ('joints', 'odom', 'com'):
        assert sync.offer(name, 5 * T, name) is None      # a grid tick waits for its footstep
    assert sync.pending_counts() == {'joints': 1, 'odom': 1, 'com': 1, 'footstep': 0}
    assert sync.offer('footstep', 5 * T, 'step5') == expected(
        5 * T, {'joints': 'joints', 'odom': 'odom', 'com': 'com', 'footstep': 'step5'})


def test_off_grid_ticks_use_the_newest_footstep_stamped_at_or_before_them():
    sync = StampSynchronizer(LEG, 'joints', required=on_grid)
    three = ('joints', 'odom', 'com')
    assert offer_tick(sync, 0, LEG).samples['footstep'] == ('footstep', 0)
    for k in (1, 2):   # off grid: no footstep needed, the one of tick 0 is used
        match = offer_tick(sync, k * T, three)
        assert match == expected(k * T, {**own(k * T, three), 'footstep': ('footstep', 0)})
    sync.offer('footstep', 5 * T, 'step5')           # planned early for the next grid tick
    sync.offer('footstep', 3 * T, 'step3')           # an extra off-grid footstep for tick 3
    assert offer_tick(sync, 3 * T, three).samples['footstep'] == 'step3'   # its sample for t
    assert offer_tick(sync, 4 * T, three).samples['footstep'] == 'step3'   # step5 is newer than t
    assert sync.pending_counts()['footstep'] == 1
    assert offer_tick(sync, 5 * T, three).samples['footstep'] == 'step5'   # pending: completes at once
    assert not sync.counters


def test_off_grid_ticks_never_wait_and_pass_none_before_any_footstep():
    sync = StampSynchronizer(LEG, 'joints', required=on_grid)
    match = offer_tick(sync, T, ('odom', 'com', 'joints'))
    assert match == expected(T, {**own(T, ('joints', 'odom', 'com')), 'footstep': None})


def test_an_input_not_required_takes_the_newest_and_drops_the_older_pending_ones():
    sync = StampSynchronizer(('joints', 'stance'), 'joints', required=lambda name, stamp: False)
    sync.offer('stance', 2 * T, 'b')
    sync.offer('stance', T, 'a')
    sync.offer('stance', 9 * T, 'future')
    assert sync.offer('joints', 4 * T, 'j4') == expected(4 * T, {'joints': 'j4', 'stance': 'b'})
    assert sync.counters == Counter({'stance.dropped': 1})          # 'a': stamped <= t, unused
    assert sync.pending_counts() == {'joints': 0, 'stance': 1}      # 'future' waits
    sync.offer('stance', 2 * T, 'b again')                          # the stamp in use: duplicate
    sync.offer('stance', 3 * T, 'late but newer')                   # older than the match, newer than 'b'
    assert sync.offer('joints', 5 * T, 'j5').samples['stance'] == 'late but newer'
    sync.offer('stance', T, 'older than in use')
    assert sync.offer('joints', 6 * T, 'j6').samples['stance'] == 'late but newer'
    assert sync.counters == Counter({'stance.dropped': 1, 'stance.duplicate': 1,
                                     'stance.out_of_order': 1})


def test_a_sample_of_the_last_matchs_stamp_is_new_for_an_input_not_required_then():
    # Answering tick t, the leg controller's stance foot (stamped t) reaches the estimator after
    # the estimator's match at t: it is not a duplicate but the newest stance for tick t + 1.
    sync = StampSynchronizer(('imu', 'joints', 'stance'), 'joints',
                             required=lambda name, stamp: name != 'stance')
    assert offer_tick(sync, 7 * T, ('imu', 'joints')).samples['stance'] is None
    assert sync.offer('stance', 7 * T, 'left') is None
    assert offer_tick(sync, 8 * T, ('imu', 'joints')).samples['stance'] == 'left'
    assert sync.offer('stance', 7 * T, 'left again') is None        # now the stamp in use
    assert sync.counters == Counter({'stance.duplicate': 1})


def test_the_trigger_is_required_even_when_required_says_no():
    sync = StampSynchronizer(('joints', 'odom'), 'joints', required=lambda name, stamp: False)
    assert sync.offer('odom', T, 'o') is None                      # no tick without the trigger
    assert sync.offer('joints', T, 'j') == expected(T, {'joints': 'j', 'odom': 'o'})


# ------------------------------------------------------------------------------ exact: accounting

@pytest.mark.parametrize('seed', range(6))
def test_every_sample_is_used_pending_or_counted_once(seed):
    # Random overlapping ticks, shuffled, with duplicates, losses and a reset part way: whatever
    # happens, each offer ends in exactly one place.
    rng = random.Random(seed)
    sync = StampSynchronizer(LEG, 'joints', max_pending=rng.choice([2, 5, 50]))
    offers = []
    for stamps in (range(0, 40), range(0, 15)):          # the second timeline: a sim reset
        for k in stamps:
            for name in LEG:
                if rng.random() < 0.05:
                    continue                                  # lost
                offers.append((name, k * T))
                if rng.random() < 0.05:
                    offers.append((name, k * T))              # duplicated
        window = offers[-4 * len(stamps):]
        offers[-len(window):] = sorted(window, key=lambda item: item[1] + rng.randrange(4 * T))
    used = 0
    for name, stamp in offers:
        match = sync.offer(name, stamp, (name, stamp))
        if match is not None:
            assert all(sample == (key, match.stamp_ns) for key, sample in match.samples.items())
            used += len(match.samples)
    assert sync.matches > 10 and sync.restarts == 1
    assert {key.split('.')[1] for key in sync.counters} == {'duplicate', 'out_of_order', 'dropped'}
    assert len(offers) == used + sum(sync.counters.values()) + sum(sync.pending_counts().values())


# ------------------------------------------------------------------------------ exact: node behaviour

def test_lockstep_leg_controller_cycle():
    # The cycle of the contract: joint states first, then the estimates, then the footstep; every
    # tick is answered exactly once and nothing is ever counted.
    sync = StampSynchronizer(LEG, 'joints')
    for k in range(200):
        match = offer_tick(sync, k * T)
        assert match == expected(k * T, own(k * T))
    assert sync.matches == 200 and not sync.counters


def test_reset_forgets_samples_and_the_last_match_but_keeps_counters():
    sync = StampSynchronizer(('imu', 'joints'), 'joints')
    offer_tick(sync, 9 * T, ('imu', 'joints'))
    sync.offer('imu', 9 * T, 'dup')
    sync.offer('imu', 10 * T, 'pending')
    sync.reset()
    assert sync.pending_counts() == {'imu': 0, 'joints': 0} and sync.last_stamp_ns is None
    assert sync.counters == Counter({'imu.duplicate': 1})
    assert offer_tick(sync, 0, ('imu', 'joints')) == expected(0, own(0, ('imu', 'joints')))
    assert sync.restarts == 0


# ------------------------------------------------------------------------------ latest mode

def latest(**kwargs):
    return StampSynchronizer(LEG, 'joints', mode='latest', **kwargs)


def test_latest_each_trigger_computes_at_once_with_the_newest_of_the_others():
    sync = latest()
    sync.offer('odom', T, 'o1')
    sync.offer('com', T, 'c1')
    sync.offer('footstep', T, 'f1')
    sync.offer('odom', 2 * T, 'o2')
    assert sync.offer('joints', 3 * T, 'j3') == expected(3 * T, {'joints': 'j3', 'odom': 'o2',
                                                                 'com': 'c1', 'footstep': 'f1'})
    assert sync.offer('joints', 4 * T, 'j4') == expected(4 * T, {'joints': 'j4', 'odom': 'o2',
                                                                 'com': 'c1', 'footstep': 'f1'})
    assert sync.pending_counts() == dict.fromkeys(LEG, 1)
    assert not sync.counters and sync.matches == 2


def test_latest_out_of_order_and_duplicates_are_ignored_and_counted():
    sync = latest()
    for name in ('odom', 'com', 'footstep'):
        sync.offer(name, 5 * T, name + '5')
    sync.offer('odom', 4 * T, 'older')                  # older than the newest: out of order
    sync.offer('com', 5 * T, 'same stamp')              # duplicate: the first is kept
    match = sync.offer('joints', 6 * T, 'j6')
    assert match.samples == {'joints': 'j6', 'odom': 'odom5', 'com': 'com5', 'footstep': 'footstep5'}
    assert sync.offer('joints', 6 * T, 'j6 again') is None
    assert sync.counters == Counter({'odom.out_of_order': 1, 'com.duplicate': 1,
                                     'joints.duplicate': 1})


def test_latest_missing_required_input_means_no_computation_and_optional_inputs_pass_none():
    sync = latest(required=lambda name, stamp: name != 'footstep')
    sync.offer('odom', T, 'o1')
    assert sync.offer('joints', T, 'j1') is None
    assert sync.counters == Counter({'com.missing': 1})
    sync.offer('com', T, 'c1')
    assert sync.offer('joints', 2 * T, 'j2') == expected(2 * T, {'joints': 'j2', 'odom': 'o1',
                                                                 'com': 'c1', 'footstep': None})


def test_latest_stale_inputs_block_the_computation_and_are_counted_per_input():
    sync = latest(max_age_ns=4 * T)
    for name in ('odom', 'com', 'footstep'):
        sync.offer(name, 10 * T, name)
    sync.offer('footstep', 12 * T, 'f12')
    assert sync.offer('joints', 14 * T, 'j14') is not None    # 10 = 14 - 4: exactly at the limit
    assert sync.offer('joints', 15 * T, 'j15') is None         # 10 < 15 - 4: odom and com stale
    assert sync.counters == Counter({'odom.stale': 1, 'com.stale': 1})
    sync.offer('odom', 16 * T, 'o16')                          # newer than the next trigger: fine
    assert sync.offer('joints', 15 * T + 1, 'j') is None       # com still stale
    sync.offer('com', 15 * T, 'c15')
    match = sync.offer('joints', 15 * T + 2, 'j')
    assert match.samples == {'joints': 'j', 'odom': 'o16', 'com': 'c15', 'footstep': 'f12'}
    assert sync.counters == Counter({'odom.stale': 1, 'com.stale': 2})


def test_latest_max_age_per_input_and_stale_inputs_not_required():
    sync = latest(max_age_ns={'joints': None, 'odom': 2 * T, 'com': None, 'footstep': 0},
                  required=on_grid)
    for name in ('odom', 'com', 'footstep'):
        sync.offer(name, 0, name)
    assert sync.offer('joints', 2 * T, 'j2') is not None       # footstep old but not required
    assert sync.offer('joints', 5 * T, 'j5') is None           # grid: the footstep must be fresh
    assert sync.counters == Counter({'odom.stale': 1, 'footstep.stale': 1})
    sync.offer('odom', 5 * T, 'o5')
    sync.offer('footstep', 5 * T, 'f5')
    assert sync.offer('joints', 5 * T + 1, 'j').samples['footstep'] == 'f5'


def test_latest_time_going_back_forgets_newer_samples_and_flags_the_next_match():
    sync = latest()
    for name in ('odom', 'com', 'footstep'):
        sync.offer(name, 100 * T, name + ' old')
    sync.offer('footstep', 0, 'rejected')          # older than its newest: out of order
    assert sync.offer('joints', 100 * T, 'j100') is not None
    sync.offer('footstep', 101 * T, 'old timeline')
    # Sim reset: the trigger goes back to 0. Every other newest is stamped after 0: forgotten.
    assert sync.offer('joints', 0, 'j0') is None
    assert sync.counters == Counter({'footstep.out_of_order': 1, 'odom.missing': 1,
                                     'com.missing': 1, 'footstep.missing': 1})
    assert sync.pending_counts() == {'joints': 1, 'odom': 0, 'com': 0, 'footstep': 0}
    for name in ('odom', 'com', 'footstep'):
        sync.offer(name, 0, name + ' new')         # accepted now
    match = sync.offer('joints', T, 'j1')
    assert match == expected(T, {'joints': 'j1', 'odom': 'odom new', 'com': 'com new',
                                 'footstep': 'footstep new'}, restarted=True)
    assert not sync.offer('joints', 2 * T, 'j2').restarted
    assert sync.restarts == 1


def test_latest_time_going_back_keeps_samples_not_newer_than_the_trigger():
    sync = latest()
    sync.offer('odom', 50 * T, 'o50')
    sync.offer('com', 2 * T, 'c2')
    sync.offer('footstep', 3 * T, 'f3')
    sync.offer('joints', 50 * T, 'j50')
    match = sync.offer('joints', 3 * T, 'j3')      # back to 3: odom 50 forgotten, com 2, footstep 3 kept
    assert match is None and sync.counters == Counter({'odom.missing': 1})
    sync.offer('odom', 3 * T, 'o3')
    assert sync.offer('joints', 4 * T, 'j4') == expected(
        4 * T, {'joints': 'j4', 'odom': 'o3', 'com': 'c2', 'footstep': 'f3'}, restarted=True)


def test_latest_going_back_before_any_match_is_no_restart():
    sync = latest()
    sync.offer('joints', 10 * T, 'j')
    sync.offer('joints', 0, 'j')
    for name in ('odom', 'com', 'footstep'):
        sync.offer(name, 0, name)
    assert sync.offer('joints', T, 'j1').restarted is False


# ------------------------------------------------------------------------------ construction

@pytest.mark.parametrize('kwargs, message', [
    (dict(inputs=(), trigger='a'), 'distinct'),
    (dict(inputs=('a', 'a'), trigger='a'), 'distinct'),
    (dict(inputs=('a', 'b'), trigger='c'), 'trigger'),
    (dict(inputs=('a', 'b'), trigger='a', mode='lockstep'), 'mode'),
    (dict(inputs=('a', 'b'), trigger='a', max_pending=0), 'max_pending'),
    (dict(inputs=('a', 'b'), trigger='a', max_pending={'a': 3}), 'max_pending'),
    (dict(inputs=('a', 'b'), trigger='a', max_age_ns=-1), 'max_age_ns'),
    (dict(inputs=('a', 'b'), trigger='a', max_age_ns={'a': 1, 'b': 2, 'c': 3}), 'max_age_ns'),
])
def test_bad_construction_is_refused_with_the_reason(kwargs, message):
    with pytest.raises(ValueError, match=message):
        StampSynchronizer(**kwargs)


def test_an_unknown_input_name_raises_key_error():
    for mode in ('exact', 'latest'):
        with pytest.raises(KeyError):
            StampSynchronizer(('a', 'b'), 'a', mode=mode).offer('c', 0, None)


def test_synchronized_callback_decodes_offers_and_rejects():
    # The node shells' subscription callback: a decoded sample is offered under its stamp, a match
    # reaches on_match, a message the decoder refuses reaches reject and is never offered.
    from types import SimpleNamespace

    from harpy_msgs_py.synchronizer import synchronized_callback
    sync = StampSynchronizer(('a', 'b'), trigger='a', mode='exact')
    matches, rejected = [], []

    def decode(message):
        if message is None:
            raise ValueError('bad message')
        return SimpleNamespace(stamp_ns=message)
    feed_a = synchronized_callback(sync, 'a', decode, matches.append, rejected.append)
    feed_b = synchronized_callback(sync, 'b', decode, matches.append, rejected.append)
    feed_a(None)
    feed_a(5)
    assert matches == [] and [str(error) for error in rejected] == ['bad message']
    feed_b(5)
    assert [match.stamp_ns for match in matches] == [5]
    assert sync.pending_counts() == {'a': 0, 'b': 0}


@pytest.mark.parametrize('mode', ['exact', 'latest'])
def test_synchronized_callback_reports_a_repeat_of_the_last_trigger_stamp_in_exact_mode(mode):
    # A lockstep sim sends a tick again when no answer came; the node must then answer again. Only
    # the trigger's repeat of the last match counts (a second 'b' sample, a trigger sample of an
    # older or pending tick, do not); in latest mode a repeated stamp is only a duplicate.
    from types import SimpleNamespace

    from harpy_msgs_py.synchronizer import synchronized_callback
    sync = StampSynchronizer(('a', 'b'), trigger='a', mode=mode)
    matches, repeats = [], []

    def decode(message):
        return SimpleNamespace(stamp_ns=message)

    def feed(name):
        return synchronized_callback(sync, name, decode, matches.append, pytest.fail,
                                     on_repeat=lambda: repeats.append(sync.last_stamp_ns))
    feed_a, feed_b = feed('a'), feed('b')
    feed_b(5)
    feed_a(5)
    assert [match.stamp_ns for match in matches] == [5] and repeats == []
    feed_b(5)
    assert repeats == []
    feed_a(5)
    feed_a(5)
    assert repeats == ([5, 5] if mode == 'exact' else [])
    feed_a(7)                            # pending (exact) for want of 'b': not a repeat
    feed_a(7)
    assert repeats == ([5, 5] if mode == 'exact' else [])


def test_synchronized_callback_hands_unmatched_samples_to_on_unmatched():
    # The leg controller's joint states: a sample that completes no computation (here 'b' before
    # its trigger) goes to on_unmatched; a matching one and a refused one do not.
    from types import SimpleNamespace

    from harpy_msgs_py.synchronizer import synchronized_callback
    sync = StampSynchronizer(('a', 'b'), trigger='a', mode='exact')
    matches, rejected, unmatched = [], [], []

    def decode(message):
        if message is None:
            raise ValueError('bad message')
        return SimpleNamespace(stamp_ns=message)
    feed_a = synchronized_callback(sync, 'a', decode, matches.append, rejected.append)
    feed_b = synchronized_callback(sync, 'b', decode, matches.append, rejected.append,
                                   on_unmatched=unmatched.append)
    feed_b(None)
    feed_b(5)
    assert [sample.stamp_ns for sample in unmatched] == [5] and len(rejected) == 1
    feed_a(5)
    assert [match.stamp_ns for match in matches] == [5] and len(unmatched) == 1
