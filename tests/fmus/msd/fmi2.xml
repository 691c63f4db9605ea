<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="msd" guid="{a3d9e5f1-2c47-4b8e-9f60-7e1d2c3b4a55}"
  description="mass-spring-damper driven by a force" generationTool="skidsteer-cosim tests"
  numberOfEventIndicators="0">
  <ModelExchange modelIdentifier="msd" canGetAndSetFMUstate="true" providesDirectionalDerivative="true"/>
  <UnitDefinitions>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="m/s2"><BaseUnit m="1" s="-2"/></Unit>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="kg"><BaseUnit kg="1"/></Unit>
    <Unit name="N.s/m"><BaseUnit kg="1" s="-1"/></Unit>
    <Unit name="N/m"><BaseUnit kg="1" s="-2"/></Unit>
  </UnitDefinitions>
  <ModelVariables>
    <ScalarVariable name="x" valueReference="1" causality="output" variability="continuous" initial="exact" description="position"><Real unit="m" start="0.1"/></ScalarVariable>
    <ScalarVariable name="der(x)" valueReference="2" causality="local" variability="continuous" initial="calculated"><Real unit="m/s" derivative="1"/></ScalarVariable>
    <ScalarVariable name="v" valueReference="3" causality="output" variability="continuous" initial="exact" description="velocity"><Real unit="m/s" start="0"/></ScalarVariable>
    <ScalarVariable name="der(v)" valueReference="4" causality="local" variability="continuous" initial="calculated"><Real unit="m/s2" derivative="3"/></ScalarVariable>
    <ScalarVariable name="F" valueReference="5" causality="input" variability="continuous" description="applied force"><Real unit="N" start="0"/></ScalarVariable>
    <ScalarVariable name="m" valueReference="6" causality="parameter" variability="fixed" initial="exact"><Real unit="kg" start="1" min="0"/></ScalarVariable>
    <ScalarVariable name="c" valueReference="7" causality="parameter" variability="fixed" initial="exact"><Real unit="N.s/m" start="0.4"/></ScalarVariable>
    <ScalarVariable name="k" valueReference="8" causality="parameter" variability="fixed" initial="exact"><Real unit="N/m" start="4"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="1" dependencies="1"/>
      <Unknown index="3" dependencies="3"/>
    </Outputs>
    <Derivatives>
      <Unknown index="2" dependencies="3"/>
      <Unknown index="4" dependencies="1 3 5"/>
    </Derivatives>
    <InitialUnknowns>
      <Unknown index="2" dependencies="3"/>
      <Unknown index="4" dependencies="1 3 5 6 7 8"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
