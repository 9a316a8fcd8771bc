<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Counter" guid="{6f1c2a52-8d7e-4b0c-9a51-counter00001}"
  description="Counts its steps: Integer, Boolean and String outputs (written in C)"
  variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="Counter" canHandleVariableCommunicationStepSize="true"/>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.1"/>
  <ModelVariables>
    <ScalarVariable name="count" valueReference="0" causality="output" variability="discrete" initial="exact"
      description="steps taken times increment"><Integer start="0"/></ScalarVariable>
    <ScalarVariable name="increment" valueReference="1" causality="parameter" variability="fixed"
      description="added to count at every step"><Integer start="1"/></ScalarVariable>
    <ScalarVariable name="odd" valueReference="0" causality="output" variability="discrete" initial="exact"
      description="count is odd"><Boolean start="false"/></ScalarVariable>
    <ScalarVariable name="enabled" valueReference="1" causality="parameter" variability="fixed"
      description="count only while true"><Boolean start="true"/></ScalarVariable>
    <ScalarVariable name="text" valueReference="0" causality="output" variability="discrete"
      description="the count in words, e.g. count 3"><String/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="1" dependencies=""/><Unknown index="3" dependencies=""/><Unknown index="5" dependencies=""/></Outputs>
  </ModelStructure>
</fmiModelDescription>
