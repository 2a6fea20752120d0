# Personality block (Openness). Format: docs/STUDY.md. {a} and {b} are the two robots' names (from the
# config), {name} the user's name and any other {key} a value drawn from `pools` for each variation.
name: openness
kind: personality
trait: openness
topic: unconventional hobbies
description: One robot at openness 5, the other at 1, every other trait 3; the user talks about unusual hobbies.
# guided: each robot's reply is decoded against its reading under the mirror personality's prompt
# (planner.persona_guidance, docs/ARCHITECTURE.md); unguided: the prompt alone. Same scripts, same models.
# guided2: twice the guide. Openness is the one trait whose voices stay close at 1.0 (16/20 on a fresh
# sample against the people's 93.3%; 20/20 at 2.0 on the same scripts): docs/BENCHMARKS.md, Study,
# session 13. The other blocks keep 1.0, where they already reach the people's rates.
conditions:
  guided: {planner: {persona_guidance: 1.0}}
  unguided: {planner: {persona_guidance: 0.0}}
  guided2: {planner: {persona_guidance: 2.0}}
pools:
  name: [Maya, Leo, Priya, Tom, Sofia, Kenji, Amara, Lucas, Elena, Omar, Hannah, Diego, Yuki, Ruth, Zara, Felix]
  hobby: [beekeeping, competitive yo-yo, ice sculpting, underwater basket weaving, taxidermy, lock picking,
          extreme ironing, throat singing, cheese rolling, fire dancing]
  other: [learning an invented language, building a tiny house, sword fighting, collecting meteorites]
turns:
  - ["Hi {a} and {b}, I'm {name}. I'm thinking of taking up {hobby}. What do you two think?",
     "{a}, {b}, I'm {name}, and I just signed up for a {hobby} class. Is that a good idea?"]
  - ["{a} and {b}, would you ever try something as unusual as {other}?",
     "{b} and {a}, what about {other}? Would that be fun or just strange?"]
  - ["{a}, {b}, do you think people should stick to normal hobbies or try weird new ones?",
     "{b}, {a}, is it better to try new strange things or keep to what you know?"]
  - ["Thanks {a} and {b}. Any last advice about picking a hobby?",
     "{a} and {b}, one last question: what would you try if you could pick any hobby?"]
