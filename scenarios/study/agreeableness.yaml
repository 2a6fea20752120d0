# Personality block (Agreeableness). Format: docs/STUDY.md.
name: agreeableness
kind: personality
trait: agreeableness
topic: feedback on a podcast idea
description: One robot at agreeableness 5, the other at 1, every other trait 3; the user asks for feedback on a podcast idea.
# guided: each robot's reply is decoded against its reading under the mirror personality's prompt
# (planner.persona_guidance, docs/ARCHITECTURE.md); unguided: the prompt alone. Same scripts, same models.
conditions:
  guided: {planner: {persona_guidance: 1.0}}
  unguided: {planner: {persona_guidance: 0.0}}
pools:
  name: [Maya, Leo, Priya, Tom, Sofia, Kenji, Amara, Lucas, Elena, Omar, Hannah, Diego, Yuki, Ruth, Zara, Felix]
  idea: [a podcast reviewing breakfast cereals, a podcast about the history of socks, a podcast where I interview my cat,
         a podcast ranking every bus route in town, a podcast about forgotten board games, a podcast on cloud shapes]
  length: [three hours, ten minutes, two hours, forty-five minutes]
turns:
  - ["Hi {a} and {b}, I'm {name}. I want to start {idea}. What do you think?",
     "{a}, {b}, I'm {name}. Honest opinions please: I'm launching {idea}."]
  - ["{a} and {b}, each episode would be {length} long. Is that good?",
     "{b} and {a}, I plan episodes of {length}. Too long or too short?"]
  - ["{a}, {b}, my friend says the idea is boring. Is she right?",
     "{b}, {a}, someone told me nobody would listen. What do you say to that?"]
  - ["Thanks {a} and {b}. Would you listen to it?",
     "{a} and {b}, last question: should I go ahead with it?"]
