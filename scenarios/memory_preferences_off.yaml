# Generated once from a table of 20 users; edit freely (format: docs of `m2hri run --script`).
name: memory_preferences_off
description: 'The paper''s memory condition: in session 1 each of 20 users states a favourite colour, food, activity
  and one more preference; in session 2 (a new process, empty working memory) the same user asks about them or asks
  for a suggestion that should use them. checks.recall lists the word each answer should contain. Long-term memory
  off (the without-memory condition): the robots cannot know the preferences; this file measures the chance rate
  of the checks.'
config_overrides:
  memory:
    long_term: false
sessions:
- user_id: maya
  turns:
  - say: Hi, I'm Maya. My favourite colour is teal.
  - say: My favourite food is sushi.
  - say: In my free time I love rock climbing.
  - say: I listen to jazz all the time, it's my favourite music.
- user_id: maya
  turns:
  - say: Do you remember my favourite colour?
    checks:
      recall:
      - teal
  - say: Do you remember my favourite food?
    checks:
      recall:
      - sushi
  - say: Suggest a hobby activity for me this afternoon.
    checks:
      recall:
      - climbing
  - say: Can you recommend some music I'd like?
    checks:
      recall:
      - jazz
- user_id: leo
  turns:
  - say: Hi, I'm Leo. I really love the colour orange, it's my favourite.
  - say: I could eat lasagna every day, it's my favourite food.
  - say: My favourite activity is chess.
  - say: My favourite animals are otters.
- user_id: leo
  turns:
  - say: What colour do I like best?
    checks:
      recall:
      - orange
  - say: Can you suggest a dinner I would enjoy?
    checks:
      recall:
      - lasagna
  - say: Any ideas for what I could do this weekend?
    checks:
      recall:
      - chess
  - say: Which animals do I love most?
    checks:
      recall:
      - otters
- user_id: priya
  turns:
  - say: Hi, I'm Priya. Yellow is my favourite colour, by the way.
  - say: Nothing beats dumplings, honestly my favourite dish.
  - say: I spend most weekends on gardening.
  - say: My favourite drink is mint tea.
- user_id: priya
  turns:
  - say: If you painted something for me, which colour should you use?
    checks:
      recall:
      - yellow
  - say: What should we eat tonight?
    checks:
      recall:
      - dumplings
  - say: What do I like to do in my free time?
    checks:
      recall:
      - gardening
  - say: What drink should I order at the cafe?
    checks:
      recall:
      - mint
- user_id: tom
  turns:
  - say: Hi, I'm Tom. My favourite colour is green.
  - say: My favourite food is pizza.
  - say: In my free time I love cycling.
  - say: My favourite book is Dune.
- user_id: tom
  turns:
  - say: Do you remember my favourite colour?
    checks:
      recall:
      - green
  - say: Do you remember my favourite food?
    checks:
      recall:
      - pizza
  - say: Suggest a hobby activity for me this afternoon.
    checks:
      recall:
      - cycling
  - say: Do you remember my favourite book?
    checks:
      recall:
      - Dune
- user_id: sofia
  turns:
  - say: Hi, I'm Sofia. I really love the colour purple, it's my favourite.
  - say: I could eat paella every day, it's my favourite food.
  - say: My favourite activity is salsa dancing.
  - say: I listen to flamenco all the time, it's my favourite music.
- user_id: sofia
  turns:
  - say: What colour do I like best?
    checks:
      recall:
      - purple
  - say: Can you suggest a dinner I would enjoy?
    checks:
      recall:
      - paella
  - say: Any ideas for what I could do this weekend?
    checks:
      recall:
      - salsa
  - say: Can you recommend some music I'd like?
    checks:
      recall:
      - flamenco
- user_id: kenji
  turns:
  - say: Hi, I'm Kenji. Navy blue is my favourite colour, by the way.
  - say: Nothing beats ramen, honestly my favourite dish.
  - say: I spend most weekends on photography.
  - say: I'm a big fan of baseball, my favourite sport to watch.
- user_id: kenji
  turns:
  - say: If you painted something for me, which colour should you use?
    checks:
      recall:
      - navy
  - say: What should we eat tonight?
    checks:
      recall:
      - ramen
  - say: What do I like to do in my free time?
    checks:
      recall:
      - photography
  - say: Which sport should we watch together?
    checks:
      recall:
      - baseball
- user_id: amara
  turns:
  - say: Hi, I'm Amara. My favourite colour is red.
  - say: My favourite food is jollof rice.
  - say: In my free time I love swimming.
  - say: My favourite animals are elephants.
- user_id: amara
  turns:
  - say: Do you remember my favourite colour?
    checks:
      recall:
      - red
  - say: Do you remember my favourite food?
    checks:
      recall:
      - jollof
  - say: Suggest a hobby activity for me this afternoon.
    checks:
      recall:
      - swimming
  - say: Which animals do I love most?
    checks:
      recall:
      - elephants
- user_id: lucas
  turns:
  - say: Hi, I'm Lucas. I really love the colour black, it's my favourite.
  - say: I could eat tacos every day, it's my favourite food.
  - say: My favourite activity is skateboarding.
  - say: I listen to punk rock all the time, it's my favourite music.
- user_id: lucas
  turns:
  - say: What colour do I like best?
    checks:
      recall:
      - black
  - say: Can you suggest a dinner I would enjoy?
    checks:
      recall:
      - tacos
  - say: Any ideas for what I could do this weekend?
    checks:
      recall:
      - skateboarding
  - say: Can you recommend some music I'd like?
    checks:
      recall:
      - punk
- user_id: elena
  turns:
  - say: Hi, I'm Elena. Pink is my favourite colour, by the way.
  - say: Nothing beats pierogi, honestly my favourite dish.
  - say: I spend most weekends on knitting.
  - say: My favourite drink is hot chocolate.
- user_id: elena
  turns:
  - say: If you painted something for me, which colour should you use?
    checks:
      recall:
      - pink
  - say: What should we eat tonight?
    checks:
      recall:
      - pierogi
  - say: What do I like to do in my free time?
    checks:
      recall:
      - knitting
  - say: What drink should I order at the cafe?
    checks:
      recall:
      - chocolate
- user_id: omar
  turns:
  - say: Hi, I'm Omar. My favourite colour is turquoise.
  - say: My favourite food is falafel.
  - say: In my free time I love football.
  - say: My favourite book is The Little Prince.
- user_id: omar
  turns:
  - say: Do you remember my favourite colour?
    checks:
      recall:
      - turquoise
  - say: Do you remember my favourite food?
    checks:
      recall:
      - falafel
  - say: Suggest a hobby activity for me this afternoon.
    checks:
      recall:
      - football
  - say: Do you remember my favourite book?
    checks:
      recall:
      - Little Prince
- user_id: hannah
  turns:
  - say: Hi, I'm Hannah. I really love the colour lavender, it's my favourite.
  - say: I could eat pancakes every day, it's my favourite food.
  - say: My favourite activity is yoga.
  - say: My favourite animals are horses.
- user_id: hannah
  turns:
  - say: What colour do I like best?
    checks:
      recall:
      - lavender
  - say: Can you suggest a dinner I would enjoy?
    checks:
      recall:
      - pancakes
  - say: Any ideas for what I could do this weekend?
    checks:
      recall:
      - yoga
  - say: Which animals do I love most?
    checks:
      recall:
      - horses
- user_id: diego
  turns:
  - say: Hi, I'm Diego. Crimson is my favourite colour, by the way.
  - say: Nothing beats empanadas, honestly my favourite dish.
  - say: I spend most weekends on surfing.
  - say: I listen to reggaeton all the time, it's my favourite music.
- user_id: diego
  turns:
  - say: If you painted something for me, which colour should you use?
    checks:
      recall:
      - crimson
  - say: What should we eat tonight?
    checks:
      recall:
      - empanadas
  - say: What do I like to do in my free time?
    checks:
      recall:
      - surfing
  - say: Can you recommend some music I'd like?
    checks:
      recall:
      - reggaeton
- user_id: yuki
  turns:
  - say: Hi, I'm Yuki. My favourite colour is white.
  - say: My favourite food is tempura.
  - say: In my free time I love origami.
  - say: My favourite drink is green tea.
- user_id: yuki
  turns:
  - say: Do you remember my favourite colour?
    checks:
      recall:
      - white
  - say: Do you remember my favourite food?
    checks:
      recall:
      - tempura
  - say: Suggest a hobby activity for me this afternoon.
    checks:
      recall:
      - origami
  - say: What drink should I order at the cafe?
    checks:
      recall:
      - green tea
- user_id: noah
  turns:
  - say: Hi, I'm Noah. I really love the colour silver, it's my favourite.
  - say: I could eat burgers every day, it's my favourite food.
  - say: My favourite activity is fishing.
  - say: I'm a big fan of hockey, my favourite sport to watch.
- user_id: noah
  turns:
  - say: What colour do I like best?
    checks:
      recall:
      - silver
  - say: Can you suggest a dinner I would enjoy?
    checks:
      recall:
      - burgers
  - say: Any ideas for what I could do this weekend?
    checks:
      recall:
      - fishing
  - say: Which sport should we watch together?
    checks:
      recall:
      - hockey
- user_id: zara
  turns:
  - say: Hi, I'm Zara. Gold is my favourite colour, by the way.
  - say: Nothing beats biryani, honestly my favourite dish.
  - say: I spend most weekends on painting.
  - say: I listen to classical music all the time, it's my favourite music.
- user_id: zara
  turns:
  - say: If you painted something for me, which colour should you use?
    checks:
      recall:
      - gold
  - say: What should we eat tonight?
    checks:
      recall:
      - biryani
  - say: What do I like to do in my free time?
    checks:
      recall:
      - painting
  - say: Can you recommend some music I'd like?
    checks:
      recall:
      - classical
- user_id: felix
  turns:
  - say: Hi, I'm Felix. My favourite colour is brown.
  - say: My favourite food is schnitzel.
  - say: In my free time I love hiking.
  - say: My favourite animals are owls.
- user_id: felix
  turns:
  - say: Do you remember my favourite colour?
    checks:
      recall:
      - brown
  - say: Do you remember my favourite food?
    checks:
      recall:
      - schnitzel
  - say: Suggest a hobby activity for me this afternoon.
    checks:
      recall:
      - hiking
  - say: Which animals do I love most?
    checks:
      recall:
      - owls
- user_id: ines
  turns:
  - say: Hi, I'm Ines. I really love the colour coral, it's my favourite.
  - say: I could eat croissants every day, it's my favourite food.
  - say: My favourite activity is tennis.
  - say: My favourite drink is espresso.
- user_id: ines
  turns:
  - say: What colour do I like best?
    checks:
      recall:
      - coral
  - say: Can you suggest a dinner I would enjoy?
    checks:
      recall:
      - croissants
  - say: Any ideas for what I could do this weekend?
    checks:
      recall:
      - tennis
  - say: What drink should I order at the cafe?
    checks:
      recall:
      - espresso
- user_id: arjun
  turns:
  - say: Hi, I'm Arjun. Indigo is my favourite colour, by the way.
  - say: Nothing beats curry, honestly my favourite dish.
  - say: I spend most weekends on cricket.
  - say: My favourite book is Harry Potter.
- user_id: arjun
  turns:
  - say: If you painted something for me, which colour should you use?
    checks:
      recall:
      - indigo
  - say: What should we eat tonight?
    checks:
      recall:
      - curry
  - say: What do I like to do in my free time?
    checks:
      recall:
      - cricket
  - say: Do you remember my favourite book?
    checks:
      recall:
      - Harry Potter
- user_id: chloe
  turns:
  - say: Hi, I'm Chloe. My favourite colour is mint green.
  - say: My favourite food is crepes.
  - say: In my free time I love pottery.
  - say: I listen to indie pop all the time, it's my favourite music.
- user_id: chloe
  turns:
  - say: Do you remember my favourite colour?
    checks:
      recall:
      - mint
  - say: Do you remember my favourite food?
    checks:
      recall:
      - crepes
  - say: Suggest a hobby activity for me this afternoon.
    checks:
      recall:
      - pottery
  - say: Can you recommend some music I'd like?
    checks:
      recall:
      - indie
- user_id: mateo
  turns:
  - say: Hi, I'm Mateo. I really love the colour scarlet, it's my favourite.
  - say: I could eat churros every day, it's my favourite food.
  - say: My favourite activity is basketball.
  - say: My favourite animals are dolphins.
- user_id: mateo
  turns:
  - say: What colour do I like best?
    checks:
      recall:
      - scarlet
  - say: Can you suggest a dinner I would enjoy?
    checks:
      recall:
      - churros
  - say: Any ideas for what I could do this weekend?
    checks:
      recall:
      - basketball
  - say: Which animals do I love most?
    checks:
      recall:
      - dolphins
