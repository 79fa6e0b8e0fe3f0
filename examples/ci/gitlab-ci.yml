# Keyframe thumbnails for the motion files a merge request changes.
# Include from .gitlab-ci.yml (include: local: examples/ci/gitlab-ci.yml) or copy the jobs.
# The images and summary.md are exposed in the merge request widget ("keyframe thumbnails").
# To also post the table as a merge-request note, add a masked CI/CD variable
# THUMBS_API_TOKEN (a project access token with the api scope and the Reporter role,
# the least that may write notes); only the note job sees it in use.
stages:
  - thumbnails
  - report

keyframe-thumbnails:
  stage: thumbnails
  image: python:3.12-slim
  variables:
    GIT_DEPTH: "0"   # full history: the merge base must be there for git diff
  rules:
    - if: $CI_PIPELINE_SOURCE == "merge_request_event"
      changes:
        - "**/*.amc"
        - "**/*.bvh"
        - "**/*.asf"
  before_script:
    - apt-get update && apt-get install -y --no-install-recommends git libosmesa6 fonts-dejavu-core
    - pip install '.[render]'   # or the published package with the render extra
  script:
    # Three dots: what the merge request changed since the merge base, never what changed on
    # the target branch since. Links in summary.md point at this job's artifacts, so the
    # note renders the images.
    - >
      git diff --name-only --diff-filter=ACMR "$CI_MERGE_REQUEST_DIFF_BASE_SHA...$CI_COMMIT_SHA"
      | kaihara-kf thumbnail - -o thumbs --markdown thumbs/summary.md
      --image-url "$CI_PROJECT_URL/-/jobs/$CI_JOB_ID/artifacts/raw/thumbs"
  allow_failure:
    exit_codes: [3]   # some clips failed: the pipeline shows a warning, the summary lists them
  artifacts:
    when: always
    expose_as: "keyframe thumbnails"
    paths:
      - thumbs/   # trailing slash: expose_as needs it for a folder
    expire_in: 30 days

post-thumbnail-note:
  stage: report
  image: curlimages/curl:8.11.1
  needs:
    - job: keyframe-thumbnails
      artifacts: true
  rules:
    - if: $CI_PIPELINE_SOURCE == "merge_request_event" && $THUMBS_API_TOKEN
      changes:
        - "**/*.amc"
        - "**/*.bvh"
        - "**/*.asf"
      when: always
  script:
    - test -f thumbs/summary.md || exit 0
    - >
      curl --fail --silent --show-error --request POST
      --header "PRIVATE-TOKEN: $THUMBS_API_TOKEN"
      --data-urlencode "body@thumbs/summary.md"
      "$CI_API_V4_URL/projects/$CI_PROJECT_ID/merge_requests/$CI_MERGE_REQUEST_IID/notes"

# What a merge request changed in each motion file (kaihara-kf diff against the merge base):
# one summary with a picture per changed clip, exposed in the widget ("motion diff") and,
# with THUMBS_API_TOKEN set, posted as a merge-request note. Exit 1 (clips changed) is the
# normal case here; 3 (a clip could not be read) makes the job a warning.
motion-diff:
  stage: thumbnails
  image: python:3.12-slim
  variables:
    GIT_DEPTH: "0"   # the merge base must be in the clone: diff reads it with git cat-file
  rules:
    - if: $CI_PIPELINE_SOURCE == "merge_request_event"
      changes:
        - "**/*.amc"
        - "**/*.bvh"
        - "**/*.asf"
  before_script:
    - apt-get update && apt-get install -y --no-install-recommends git libosmesa6 fonts-dejavu-core
    - pip install '.[render]'   # or the published package with the render extra
  script:
    - set +e
    - >
      kaihara-kf diff --base "$CI_MERGE_REQUEST_DIFF_BASE_SHA" -o motion-diff --markdown motion-diff/summary.md
      --image-url "$CI_PROJECT_URL/-/jobs/$CI_JOB_ID/artifacts/raw/motion-diff"
    - status=$?
    - if [ "$status" -eq 1 ]; then status=0; fi
    - exit "$status"
  allow_failure:
    exit_codes: [3]
  artifacts:
    when: always
    expose_as: "motion diff"
    paths:
      - motion-diff/
    expire_in: 30 days

post-motion-diff-note:
  stage: report
  image: curlimages/curl:8.11.1
  needs:
    - job: motion-diff
      artifacts: true
  rules:
    - if: $CI_PIPELINE_SOURCE == "merge_request_event" && $THUMBS_API_TOKEN
      changes:
        - "**/*.amc"
        - "**/*.bvh"
        - "**/*.asf"
      when: always
  script:
    - test -f motion-diff/summary.md || exit 0
    - >
      curl --fail --silent --show-error --request POST
      --header "PRIVATE-TOKEN: $THUMBS_API_TOKEN"
      --data-urlencode "body@motion-diff/summary.md"
      "$CI_API_V4_URL/projects/$CI_PROJECT_ID/merge_requests/$CI_MERGE_REQUEST_IID/notes"
