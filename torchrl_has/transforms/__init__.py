from torchrl_has.transforms.contact import OBJECT_MOVE_THRESHOLD, ObjectContactReward
from torchrl_has.transforms.scheduler import OptionScheduler
from torchrl_has.transforms.subgoal import SubgoalTransition

__all__ = ["OBJECT_MOVE_THRESHOLD", "ObjectContactReward", "OptionScheduler", "SubgoalTransition"]
