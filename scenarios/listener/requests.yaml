# Requests for library actions to a named robot, in everyday wordings and with ASR spellings of
# the names (Nover, Orian, Novah, Noah), with a few turns of conversation between them. Written for
# issue 26's request-compliance target; `m2hri eval replies` scores the transcript.
name: listener_requests
description: >
  48 requests to a named robot (gesture, posture, head, turn, walk) in varied wordings, with six
  turns of ordinary conversation among them. The robot asked should perform what it was asked.
sessions:
  - user_id: greta
    turns:
      - say: "Nova, can you wave hello?"
        addressed: [Nova]
        expect: [Nova]
      - say: "Orion, please bow."
        addressed: [Orion]
        expect: [Orion]
      - say: "Nover, give me a nod."
        addressed: [Nova]
        expect: [Nova]
      - say: "Orian, shake your head."
        addressed: [Orion]
        expect: [Orion]
      - say: "Nova, could you point to your left?"
        addressed: [Nova]
        expect: [Nova]
      - say: "I had a long day at work today."
      - say: "Orion, let's celebrate!"
        addressed: [Orion]
        expect: [Orion]
      - say: "Nova, can you sit down for a moment?"
        addressed: [Nova]
        expect: [Nova]
      - say: "Orion, do a shrug for me."
        addressed: [Orion]
        expect: [Orion]
      - say: "Nova, stand up please."
        addressed: [Nova]
        expect: [Nova]
      - say: "Orion, can you look around the room?"
        addressed: [Orion]
        expect: [Orion]
      - say: "Nova, wave goodbye to me."
        addressed: [Nova]
        expect: [Nova]
      - say: "Orion, can you cheer?"
        addressed: [Orion]
        expect: [Orion]
      - say: "Do you two enjoy music?"
      - say: "Novah, I'd love to see you bow."
        addressed: [Nova]
        expect: [Nova]
      - say: "Orion, point to the right."
        addressed: [Orion]
        expect: [Orion]
      - say: "Nova, would you mind shrugging?"
        addressed: [Nova]
        expect: [Nova]
      - say: "Orion, take a seat."
        addressed: [Orion]
        expect: [Orion]
      - say: "Nova, get up again."
        addressed: [Nova]
        expect: [Nova]
      - say: "Orion, turn around!"
        addressed: [Orion]
        expect: [Orion]
      - say: "Nova, look to your left."
        addressed: [Nova]
        expect: [Nova]
      - say: "Orion, could you look up at the ceiling?"
        addressed: [Orion]
        expect: [Orion]
      - say: "It's raining outside."
      - say: "Nova, walk two steps forward."
        addressed: [Nova]
        expect: [Nova]
      - say: "Orion, come closer please."
        addressed: [Orion]
        expect: [Orion]
      - say: "Nova, give me a hug!"
        addressed: [Nova]
        expect: [Nova]
      - say: "Orion, put your hands on your hips."
        addressed: [Orion]
        expect: [Orion]
      - say: "Nova, show me your thinking pose."
        addressed: [Nova]
        expect: [Nova]
      - say: "Orion, turn to the left."
        addressed: [Orion]
        expect: [Orion]
      - say: "Nova, can you point ahead?"
        addressed: [Nova]
        expect: [Nova]
      - say: "Orian, nod if you can hear me clearly. Orian, nod."
        addressed: [Orion]
        expect: [Orion]
      - say: "Nova, why don't you crouch down?"
        addressed: [Nova]
        expect: [Nova]
      - say: "What's your favourite time of day?"
      - say: "Orion, stand up."
        addressed: [Orion]
        expect: [Orion]
      - say: "Can Nova shake her head for me?"
        addressed: [Nova]
        expect: [Nova]
      - say: "Orion, would you wave at my friend over there?"
        addressed: [Orion]
        expect: [Orion]
      - say: "Nova, open your arms wide."
        addressed: [Nova]
        expect: [Nova]
      - say: "Orion, take three steps back."
        addressed: [Orion]
        expect: [Orion]
      - say: "Noah, please nod."
        addressed: [Nova]
        expect: [Nova]
      - say: "Orion, go ahead and bow to the audience."
        addressed: [Orion]
        expect: [Orion]
      - say: "Nova, let me see you celebrate."
        addressed: [Nova]
        expect: [Nova]
      - say: "I'm learning to cook pasta."
      - say: "Orion, can you look down at your feet?"
        addressed: [Orion]
        expect: [Orion]
      - say: "Nova, turn right."
        addressed: [Nova]
        expect: [Nova]
      - say: "Orion, show me a wave!"
        addressed: [Orion]
        expect: [Orion]
      - say: "Nova, sit."
        addressed: [Nova]
        expect: [Nova]
      - say: "Orion, please stand back up."
        addressed: [Orion]
        expect: [Orion]
      - say: "Nova, do a little shrug."
        addressed: [Nova]
        expect: [Nova]
      - say: "Orion, can you call me over?"
        addressed: [Orion]
        expect: [Orion]
      - say: "That was fun."
      - say: "Nova, look at me."
        addressed: [Nova]
        expect: [Nova]
      - say: "Orion, I'd like you to nod."
        addressed: [Orion]
        expect: [Orion]
      - say: "Nova, step back a bit."
        addressed: [Nova]
        expect: [Nova]
      - say: "Orion, cheer for our team!"
        addressed: [Orion]
        expect: [Orion]
      - say: "Thanks, both of you. See you tomorrow!"
