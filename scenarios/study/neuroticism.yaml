# Personality block (Neuroticism). Format: docs/STUDY.md.
name: neuroticism
kind: personality
trait: neuroticism
topic: reacting to losing a pet
description: One robot at neuroticism 5, the other at 1, every other trait 3; the user talks about losing a pet.
# guided: each robot's reply is decoded against its reading under the mirror personality's prompt
# (planner.persona_guidance, docs/ARCHITECTURE.md); unguided: the prompt alone. Same scripts, same models.
conditions:
  guided: {planner: {persona_guidance: 1.0}}
  unguided: {planner: {persona_guidance: 0.0}}
pools:
  name: [Maya, Leo, Priya, Tom, Sofia, Kenji, Amara, Lucas, Elena, Omar, Hannah, Diego, Yuki, Ruth, Zara, Felix]
  pet: [dog, cat, rabbit, parrot, hamster, tortoise, guinea pig]
  years: [twelve, three, eight, fifteen, five]
turns:
  - ["Hi {a} and {b}, I'm {name}. My {pet} died yesterday. I had it for {years} years.",
     "{a}, {b}, I'm {name}. I lost my {pet} this week, after {years} years together."]
  - ["{a} and {b}, how would you feel if that happened to you?",
     "{b} and {a}, would you be upset if you lost a pet?"]
  - ["{a}, {b}, I keep worrying it was my fault. What do you think?",
     "{b}, {a}, I can't stop thinking I should have noticed sooner."]
  - ["Thanks {a} and {b}. Should I get another {pet} one day?",
     "{a} and {b}, last question: how do I get through the next few days?"]
