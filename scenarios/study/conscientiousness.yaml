# Personality block (Conscientiousness). Format: docs/STUDY.md.
name: conscientiousness
kind: personality
trait: conscientiousness
topic: studying for an exam vs going to a party
description: One robot at conscientiousness 5, the other at 1, every other trait 3; the user must choose between studying for an exam and going to a party.
# guided: each robot's reply is decoded against its reading under the mirror personality's prompt
# (planner.persona_guidance, docs/ARCHITECTURE.md); unguided: the prompt alone. Same scripts, same models.
conditions:
  guided: {planner: {persona_guidance: 1.0}}
  unguided: {planner: {persona_guidance: 0.0}}
pools:
  name: [Maya, Leo, Priya, Tom, Sofia, Kenji, Amara, Lucas, Elena, Omar, Hannah, Diego, Yuki, Ruth, Zara, Felix]
  subject: [chemistry, history, calculus, biology, statistics, French, economics, physics]
  day: [tomorrow morning, on Friday, first thing Monday, the day after tomorrow]
turns:
  - ["Hi {a} and {b}, I'm {name}. My {subject} exam is {day}, but my friends are having a party tonight. What should I do?",
     "{a}, {b}, I'm {name}. There's a big party tonight and my {subject} exam is {day}. Study or party?"]
  - ["{a} and {b}, I haven't made a study plan yet. How would you prepare?",
     "{b} and {a}, how would you organise the revision for {subject}?"]
  - ["{a}, {b}, what if I go to the party for just a couple of hours?",
     "{b}, {a}, could I study a bit now and then go to the party anyway?"]
  - ["Thanks {a} and {b}. What should I do right now?",
     "{a} and {b}, last question: what's your final advice for tonight?"]
