"""The topics the bag tools read, and the type each is read as (names: :mod:`harpy_msgs_py.topic_names`)."""

from harpy_msgs_py import topic_names

GROUND_TRUTH = topic_names.GROUND_TRUTH.name
ESTIMATE = topic_names.STATE_ESTIMATE.name
COM = topic_names.COM_ESTIMATE.name
CONTROL_EFFORT = topic_names.CONTROL_EFFORT.name
JOINT_COMMANDS = topic_names.JOINT_COMMANDS.name
CAPTURE_POINT = topic_names.CAPTURE_POINT.name
FOOTSTEP = topic_names.FOOTSTEP.name
DIAGNOSTICS = topic_names.DIAGNOSTICS.name
PLOTTED_TYPES = {topic.name: topic.type_name for topic in (
    topic_names.STATE_ESTIMATE, topic_names.GROUND_TRUTH, topic_names.COM_ESTIMATE,
    topic_names.CONTROL_EFFORT, topic_names.JOINT_COMMANDS, topic_names.CAPTURE_POINT,
    topic_names.FOOTSTEP, topic_names.DIAGNOSTICS)}
"""The topics ``harpy bag plot`` reads and the type it reads each as (the topic contract's, from
:mod:`harpy_msgs_py.topic_names`). Topics of other names or types are listed by
``harpy bag info`` and left out of the plots."""
