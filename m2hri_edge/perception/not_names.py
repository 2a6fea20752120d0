"""Common words that follow "I'm", "this is" or "call me" without being anyone's name.

Kept as data apart from the patterns in :mod:`m2hri_edge.perception.identity`. A name that is also a
common word (June, Grace, Hope) is only accepted when it is enrolled in ``perception.users``.
"""

from __future__ import annotations

_FUNCTION = """
a an the and or but so just not no nor yes yeah yep nope very really quite too also still even only
here there back home away out in on at with for to of about like from into onto over under up down off
by near inside outside around after before since until while when where why how what who whom whose
which whether if then than that this these those it its me my mine myself you your yours yourself him
his her hers herself them their theirs us our ours we they i he she one someone somebody anyone
anybody everyone everybody nobody none nothing something anything everything all both each every
either neither some any many much more most less least few several own same other another such
sure maybe perhaps probably definitely certainly actually basically literally honestly kind sort
always never often sometimes usually again once twice already soon later now today tonight tomorrow
yesterday anytime someday meanwhile instead almost nearly about around right left straight sorry
i'm i've i'd i'll it's that's there's here's he's she's we're they're you're what's who's let's
don't can't won't isn't aren't wasn't didn't doesn't haven't hasn't couldn't wouldn't shouldn't
please thanks thank welcome hello hi hey bye goodbye ok okay alright fine well oh um uh er hmm
being been be am is are was were do does did done have has had having can could will would shall
should may might must gonna wanna gotta going coming trying looking thinking wondering getting doing
"""

_STATES = """
good great nice fine ok okay well bad awful terrible wonderful amazing awesome cool excellent perfect
happy sad glad angry upset mad tired sleepy hungry thirsty bored busy free cold hot warm sick ill
better worse best worst new old young little big small tall short strong weak fast slow early late
ready done finished lost afraid scared nervous excited curious interested confused impressed
surprised sure certain right wrong alone single married pregnant retired lucky proud serious
crazy mad silly funny weird strange normal fine alive dead awake asleep open closed full empty
hard easy difficult simple important special secret private public famous rich poor safe quiet
loud calm shy nervous sorry grateful thankful honest serious hopeful jealous lonely worried
stressed relaxed comfortable uncomfortable available unavailable present absent online offline
human real fake true false sober drunk vegan vegetarian allergic diabetic deaf blind left right
lefty righty single divorced engaged widowed sorry hungover pleased delighted thrilled disappointed
annoyed furious frightened embarrassed ashamed exhausted starving freezing boiling soaked
"""

_TIME = """
monday tuesday wednesday thursday friday saturday sunday weekend weekday
january february march april may june july august september october november december
christmas easter halloween thanksgiving hanukkah ramadan diwali eid noon midnight morning afternoon
evening night day week month year spring summer autumn fall winter o'clock time
"""

_PEOPLE = """
italian german french spanish english british american canadian mexican brazilian chinese japanese
korean indian irish scottish welsh dutch swedish norwegian danish finnish polish russian ukrainian
greek turkish portuguese australian african european asian latino latina hispanic arab arabic persian
swiss austrian belgian czech slovak hungarian romanian bulgarian serbian croatian bosnian albanian
egyptian nigerian kenyan ghanaian ethiopian somali moroccan algerian tunisian lebanese syrian
iraqi iranian israeli palestinian jordanian saudi emirati pakistani bangladeshi afghan nepalese
sri lankan filipino vietnamese thai indonesian malaysian singaporean argentinian argentine colombian
chilean peruvian venezuelan cuban jamaican haitian scandinavian nordic baltic slavic jewish muslim
christian catholic protestant orthodox hindu buddhist sikh atheist agnostic pagan mormon
native foreign local international vegan vegetarian american-born
teacher student nurse doctor engineer parent mother father mum mom dad son daughter sister brother
wife husband friend colleague boss guest visitor participant user human person man woman boy girl
kid child adult retiree robot robots
"""

_INING = frozenset(
    {"sterling", "irving", "channing", "manning", "fleming", "browning", "ming", "bing", "king"}
)

NOT_NAMES = frozenset((_FUNCTION + _STATES + _TIME + _PEOPLE).split())


def is_common_word(word: str) -> bool:
    """Whether ``word`` (case-folded) is a common word rather than a name; -ing forms count as words."""
    return word in NOT_NAMES or (word.endswith("ing") and len(word) > 4 and word not in _INING)
